"""The rerun recording of a run: signals as time series, the beam deforming, a blueprint.

recording = RerunRecording("out/paper/recording.rrd", beam=BeamView(...))
system.run(t_end=0.34, loggers=[recording])    # then: rerun out/paper/recording.rrd
"""

from .beam import BeamPoints, BeamView
from .logger import RerunRecording, check_display, viewer_url, warm_up

__all__ = ["BeamPoints", "BeamView", "RerunRecording", "check_display", "viewer_url", "warm_up"]

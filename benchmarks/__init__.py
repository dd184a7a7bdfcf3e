"""Engine speed benchmarks (pytest-benchmark); the representative loop is importable."""

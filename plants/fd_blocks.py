"""The finite-difference PDE beam plant as an engine block (every FD degree of freedom kept).

The model is plants.fd's: rhoA y_tt + EI y_rrrr + c_d y_trrrr = 0 on N intervals, lumped mass,
y_r(0) = 0, y_rr(L) = y_rrr(L) = 0 and the Kelvin-Voigt-consistent shear boundary condition
(EI y_rrr + c_d y_trrr)(0) = u (docs/model.md section 7.6; not the paper's EI y_rrr(0) = u), so
momentum is conserved exactly: m y_rb'' = u. The rigid body is carried apart (exact ZOH) and only
the deflection q = y - y_rb is integrated, by one of

    exact     the exact ZOH of all N FD modes (plants.fd.fd_modal_zoh): exact in time, cheapest;
              any damping (Kelvin-Voigt or modal ratios)
    implicit  Crank-Nicolson (Newmark average acceleration) with `substeps` per sample on the
              nodal deflection (plants.fd.fd_cn_stepper; banded Cholesky once at build, banded
              substitution per substep); Kelvin-Voigt damping only; warns at build when the
              substeps leave omega_1 more than max_frequency_error off

The POI output is the cubic Hermite interpolation of plants.fd.hermite_output_row (nodal values
and five-point slopes), C1 in r_p so y stays smooth as the POI moves. Per sample: O(N) for y
(four modal rows; O(1) nodal work for implicit), O((sensors + display_points) N) for the exact
integrator's y_sensors and shape, O(sensors + display_points) for the implicit one.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from blocks import BuildError, Param, kernel, register
from blocks.kernels import assign
from blocks.memory import FLOAT_BYTES, require
from plants.beam_blocks import BeamBlock
from plants.beam_kernels import (
    bank_arrays,
    bank_update,
    cn_substeps,
    columns_dot,
    modal_hermite_dot,
    nodal_hermite,
    on_beam,
    rigid_step,
    rows_dot,
    windows_dot,
)
from plants.fd import fd_cn_stepper, fd_modal_zoh, hermite_output_row

INTEGRATORS = ("exact", "implicit")


def hermite_rows(nodes: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Nodal weight rows (len(positions), len(nodes)) of the deflection at fixed positions."""
    return np.array([hermite_output_row(nodes, r)[0] for r in positions])


def slope_rows(nodes: np.ndarray) -> np.ndarray:
    """Nodal weight rows of the slope at each node (the five-point stencils of the Hermite map)."""
    return np.array([hermite_output_row(nodes, r)[1] for r in nodes])


def as_windows(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sparse rows as (start node, weights over one window of consecutive nodes) per row."""
    nonzero = rows != 0.0
    n = rows.shape[1]
    first = nonzero.argmax(axis=1)
    last = n - 1 - nonzero[:, ::-1].argmax(axis=1)
    width = int((last - first).max()) + 1
    starts = np.minimum(first, n - width)
    weights = np.take_along_axis(rows, starts[:, None] + np.arange(width), axis=1)
    return starts.astype(np.int64), np.ascontiguousarray(weights)


def substitution_coefficients(factor: np.ndarray) -> np.ndarray:
    """Rows 1 / U_jj, U_(j-1)j / U_jj, U_(j-2)j / U_jj, U_j(j+1) / U_jj, U_j(j+2) / U_jj of the
    upper banded Cholesky factor U (cholesky_banded), for beam_kernels.banded_cholesky_solve;
    entries outside the matrix are zero."""
    inv = 1.0 / factor[2]
    c = np.zeros((5, inv.size))
    c[0] = inv
    c[1, 1:] = factor[1, 1:] * inv[1:]
    c[2, 2:] = factor[0, 2:] * inv[2:]
    c[3, :-1] = factor[1, 1:] * inv[:-1]
    c[4, :-2] = factor[0, 2:] * inv[:-2]
    return c


def window_matmul(starts: np.ndarray, weights: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """Window rows times a (nodes x k) matrix, without forming the dense rows."""
    return sum(weights[:, k, None] * matrix[starts + k] for k in range(weights.shape[1]))


EIGEN_MATRICES = 8  # N x N arrays the modal decomposition holds at once (eigh, shapes, rows)


@register
class FiniteDifferenceBeam(BeamBlock):
    """Finite-difference PDE beam plant, every DOF kept, exact or CN in time; ports of modal_beam.

    Shear boundary condition (EI y_rrr + c_d y_trrr)(0) = u: momentum is conserved exactly.

    State: exact [y_rb, y_rb', eta_1 .. eta_N, eta_1' .. eta_N'] (FD modal coordinates);
    implicit [y_rb, y_rb', q_0 .. q_N, q_0' .. q_N'] (nodal deflection); zero at t = 0.
    """

    type_name = "fd_beam"
    n_intervals = Param(
        100,
        "FD intervals N (N + 1 nodes)",
        kind="integer",
        minimum=4,
        maximum=20000,
        structural=True,
    )
    integrator = Param(INTEGRATORS[0], "time integration", kind="choice", choices=INTEGRATORS)
    substeps = Param(
        8, "Crank-Nicolson substeps per sample (implicit)", kind="integer", minimum=1, maximum=10**4
    )
    max_frequency_error = Param(
        1e-3, "warn above this CN error on omega_1 (implicit)", above=0.0, below=1.0
    )

    def check(self) -> None:
        super().check()
        if self.integrator == "implicit" and self.damping != "kelvin_voigt":
            raise BuildError(
                "the implicit integrator steps the PDE, whose damping is Kelvin-Voigt; use "
                "integrator = 'exact' for modal damping ratios",
                "damping",
            )

    def n_states(self) -> int:
        flexible = self.n_intervals + (self.integrator == "implicit")
        return 2 + 2 * flexible

    def kernel_params(self, dt: float) -> dict[str, np.ndarray]:
        if self.integrator == "exact":
            return self._exact_arrays(dt)
        return self._implicit_arrays(dt)

    def _output_positions(self) -> dict[str, np.ndarray]:
        return {"sensor": self.sensors, "display": self.display_positions()}

    def _exact_arrays(self, dt: float) -> dict[str, np.ndarray]:
        """Exact ZOH of the FD modes; nodal and slope rows of the modes for the outputs."""
        nodes = self.n_intervals + 1
        require(
            EIGEN_MATRICES * nodes**2 * FLOAT_BYTES,
            "n_intervals",
            f"the exact integrator's {nodes} x {nodes} mode matrices",
        )
        zoh = fd_modal_zoh(self.beam_parameters(self.n_intervals), self.n_intervals, dt)
        nodes, shapes = zoh.modes.r, zoh.modes.shapes
        rows = {
            name: hermite_rows(nodes, positions) @ shapes
            for name, positions in self._output_positions().items()
        }
        return {
            **bank_arrays(zoh.Phi, zoh.Gamma, zoh.rigid_Phi, zoh.rigid_Gamma),
            **_grid(nodes),
            "values": np.ascontiguousarray(shapes),
            "slopes": np.ascontiguousarray(window_matmul(*as_windows(slope_rows(nodes)), shapes)),
            "sensor_rows": np.ascontiguousarray(rows["sensor"]),
            "display_columns": np.ascontiguousarray(rows["display"].T),  # see columns_dot
        }

    def _implicit_arrays(self, dt: float) -> dict[str, np.ndarray]:
        """The factorised CN stepper, nodal windows for the outputs, scratch vectors."""
        stepper = fd_cn_stepper(
            self.beam_parameters(self.n_intervals),
            self.n_intervals,
            dt,
            substeps=self.substeps,
            max_frequency_error=float(self.max_frequency_error),
        )
        nodes = stepper.r
        arrays: dict[str, Any] = {
            "rigid_phi": stepper.rigid_Phi,
            "rigid_gamma": stepper.rigid_Gamma,
            **_grid(nodes),
            "stiffness": stepper.K_banded,
            "substitution": substitution_coefficients(stepper.S_factor),
            "load": stepper.f,
            "mass": stepper.mass,
            "step": np.array([stepper.h, stepper.damping_factor + stepper.h / 2]),
            "substeps": np.array([stepper.substeps], dtype=np.int64),
            "lagged": np.zeros(nodes.size),
            "dv": np.zeros(nodes.size),
        }
        arrays["slope_starts"], arrays["slope_weights"] = as_windows(slope_rows(nodes))
        for name, positions in self._output_positions().items():
            arrays[f"{name}_starts"], arrays[f"{name}_weights"] = as_windows(
                hermite_rows(nodes, positions)
            )
        return {name: np.ascontiguousarray(value) for name, value in arrays.items()}

    def kernels(self) -> tuple[Any, Any]:
        if self.integrator == "exact":
            return self.exact_output, bank_update
        return self.implicit_output, self.implicit_update

    @kernel
    def exact_output(t, p, x, u, y):
        r = on_beam(u.r_p[0], p.grid[1])
        y.y[0] = x[0] + modal_hermite_dot(r, p.nodes, p.grid[0], p.values, p.slopes, x, 2)
        assign(y.y_rb, x[0])  # the optional outputs (BeamBlock) by loops over their lengths
        rows_dot(p.sensor_rows, x, 2, x[0], y.y_sensors)
        columns_dot(p.display_columns, x, 2, 0.0, y.shape)

    @kernel
    def implicit_output(t, p, x, u, y):
        r = on_beam(u.r_p[0], p.grid[1])
        flexible = nodal_hermite(r, p.nodes, p.grid[0], p.slope_starts, p.slope_weights, x, 2)
        y.y[0] = x[0] + flexible
        assign(y.y_rb, x[0])
        windows_dot(p.sensor_starts, p.sensor_weights, x, 2, x[0], y.y_sensors)
        windows_dot(p.display_starts, p.display_weights, x, 2, 0.0, y.shape)

    @kernel
    def implicit_update(t, p, x, u):
        force = u.force[0]
        cn_substeps(
            x,
            p.stiffness,
            p.substitution,
            p.load,
            p.step[0],
            p.step[1],
            p.substeps[0],
            force,
            p.mass,
            p.lagged,
            p.dv,
        )
        rigid_step(x, p.rigid_phi, p.rigid_gamma, force)


def _grid(nodes: np.ndarray) -> dict[str, np.ndarray]:
    """The node positions and [1 / h, L] of the uniform grid, for the Hermite map at r_p."""
    return {"nodes": nodes, "grid": np.array([1.0 / (nodes[1] - nodes[0]), nodes[-1]])}

"""What a simulation returns: sampled states, the transition log, and a Recording view.

Both solvers (``sim.fast`` and the paper's reference ``sim.paper``) return a
:class:`SimResult`. ``to_recording()`` makes it a :class:`Recording` with the
channels a measured one has for the sensors the model represents, so every
analysis command runs on it unchanged (docs/format.md); ``io.simulation``
writes it to a file:

- ``caliper`` = rb theta_b'' / g and ``rotor`` = rb theta_r'' / g (g),
- ``normal_force`` (N), ``slip_velocity`` = theta_r' - theta_b' (rad/s).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from groanmeter.io.recording import ArrayRecording, Channel
from groanmeter.model.system import CALIPER, ROTOR, ModelSystem

STANDARD_GRAVITY = 9.80665  # m/s^2

#: One row of a transition log: time (s), 1 if a slip began (0 a stick), direction +1/-1.
TRANSITION_DTYPE = np.dtype([("time_s", "f8"), ("is_slip", "i1"), ("direction", "i1")])


@dataclass(frozen=True)
class Transition:
    """One stick/slip switch: time (s), what began, and the slip direction (+1/-1)."""

    time_s: float
    kind: Literal["slip", "stick"]
    direction: int

    def to_dict(self) -> dict:
        return {"time_s": self.time_s, "kind": self.kind, "direction": self.direction}


@dataclass
class SimResult:
    """A simulated record sampled uniformly at ``fs_hz``.

    Attributes
    ----------
    system : ModelSystem
        The model that was integrated (parameters, forcing, effects).
    time_s : (N,) array, s
    theta : (N, n_dof) array, rad
    omega : (N, n_dof) array, rad/s
    accel : (N, n_dof) array, rad/s^2
    sticking : (N,) bool array, True while r and b are locked
    normal_force_n : (N,) array, N
    transitions : list of Transition, in time order
    solver : str
    wall_time_s : float, time the solver took
    quality : dict, solver-specific indices (the paper's E_SL, residual slip velocity)
    """

    system: ModelSystem
    time_s: np.ndarray
    theta: np.ndarray
    omega: np.ndarray
    accel: np.ndarray
    sticking: np.ndarray
    normal_force_n: np.ndarray
    transitions: list[Transition]
    solver: str
    wall_time_s: float = 0.0
    quality: dict = field(default_factory=dict)

    @property
    def fs_hz(self) -> float:
        return 1.0 / (self.time_s[1] - self.time_s[0])

    @property
    def slip_velocity(self) -> np.ndarray:
        """v = theta_r' - theta_b' (rad/s)."""
        return self.omega[:, ROTOR] - self.omega[:, CALIPER]

    @property
    def slip_displacement(self) -> np.ndarray:
        """delta = theta_r - theta_b (rad), constant while sticking."""
        return self.theta[:, ROTOR] - self.theta[:, CALIPER]

    @property
    def rotor_angle(self) -> np.ndarray:
        """theta_r (rad)."""
        return self.theta[:, ROTOR]

    @property
    def rotor_speed(self) -> np.ndarray:
        """theta_r' (rad/s)."""
        return self.omega[:, ROTOR]

    def accel_g(self, coordinate: int) -> np.ndarray:
        """rb theta'' / g of one coordinate (g), as the paper plots accelerations."""
        return self.system.params.rb * self.accel[:, coordinate] / STANDARD_GRAVITY

    def transition_times(self, kind: str | None = None) -> np.ndarray:
        return np.array([t.time_s for t in self.transitions if kind in (None, t.kind)])

    # -- as a recording ---------------------------------------------------------
    CHANNELS = (
        Channel("caliper", "acceleration", "g", description="rb * theta_b'' / g (model)"),
        Channel("rotor", "acceleration", "g", description="rb * theta_r'' / g (model)"),
        Channel("normal_force", "force", "N", description="brake normal force Fn(t)"),
        Channel("slip_velocity", "velocity", "rad/s", description="theta_r' - theta_b'"),
    )

    def channel_data(self) -> np.ndarray:
        """(N, 4) samples of :attr:`CHANNELS`."""
        return np.column_stack(
            [self.accel_g(CALIPER), self.accel_g(ROTOR), self.normal_force_n, self.slip_velocity]
        )

    def to_recording(self) -> ArrayRecording:
        return ArrayRecording(self.channel_data(), self.fs_hz, list(self.CHANNELS))

    def metadata(self) -> dict:
        """Parameters, forcing, effects, solver and quality as JSON-able attributes."""
        return {
            **self.system.describe(),
            "solver": self.solver,
            "wall_time_s": self.wall_time_s,
            "quality": self.quality,
        }

    def transition_table(self) -> np.ndarray:
        """The transition log as a structured array (time_s, is_slip, direction)."""
        return np.array(
            [(t.time_s, t.kind == "slip", t.direction) for t in self.transitions],
            dtype=TRANSITION_DTYPE,
        )

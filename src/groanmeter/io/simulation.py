"""Simulations to files: a run as an HDF5 recording, a sweep as an HDF5 map.

The simulator never touches files (``sim`` imports nothing from ``io`` but
the in-memory :mod:`groanmeter.io.recording` nouns); these writers take what
it returns (:class:`groanmeter.sim.result.SimResult`,
:class:`groanmeter.sim.sweep.SweepResult`) and write it atomically
(:func:`groanmeter.io.atomic.atomic_path`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from groanmeter.io.atomic import atomic_path
from groanmeter.io.hdf5 import write_hdf5_recording


def write_simulation(path: str | Path, result) -> None:
    """A simulation (``SimResult``) as an HDF5 recording (docs/format.md) with its states.

    Root: channels ``caliper``, ``rotor``, ``normal_force``, ``slip_velocity``;
    ``states/time_s``, ``states/theta_<q>``, ``states/omega_<q>``,
    ``states/accel_<q>`` per coordinate, ``states/sticking``; ``transitions``
    (time_s, is_slip, direction); attributes ``model`` (JSON), ``solver`` and
    the parameters one by one (``param_<name>``).
    """
    system = result.system
    extra: dict[str, np.ndarray] = {"states/time_s": result.time_s}
    for i, q in enumerate(system.coordinates):
        extra[f"states/theta_{q}"] = result.theta[:, i]
        extra[f"states/omega_{q}"] = result.omega[:, i]
        extra[f"states/accel_{q}"] = result.accel[:, i]
    extra["states/sticking"] = result.sticking.astype(np.int8)
    extra["transitions"] = result.transition_table()
    attrs = {"model": json.dumps(result.metadata()), "solver": result.solver}
    attrs.update({f"param_{k}": v for k, v in system.params.to_dict().items()})
    write_hdf5_recording(
        path, result.channel_data(), result.fs_hz, list(result.CHANNELS), attrs=attrs, extra=extra
    )


def write_sweep(path: str | Path, result) -> None:
    """A sweep's map (``SweepResult``) as HDF5: grid axes, motion codes, frequencies, transitions.

    Datasets: ``axes/<name>``; ``motion_code`` (int8, grid shape; names in the
    attribute ``motion_codes`` as JSON), ``frequency_hz``,
    ``stick_phases_per_period``, ``slip_rate_hz``; ``transitions`` (flat
    structured array time_s, is_slip, direction) with ``transition_offsets``
    (C-order point k owns rows offsets[k]:offsets[k+1]). Attributes
    ``parameters`` and ``spec`` (JSON), ``wall_time_s``.
    """
    import h5py

    flat, offsets = result.transition_table()
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as h5:
        for name, axis in zip(result.names, result.axes, strict=True):
            h5[f"axes/{name}"] = axis
        h5["motion_code"] = result.motion_codes
        h5["frequency_hz"] = result.frequency_hz
        h5["stick_phases_per_period"] = result.stick_phases_per_period
        h5["slip_rate_hz"] = result.slip_rate_hz
        h5["transitions"] = flat
        h5["transition_offsets"] = offsets
        h5.attrs["parameters"] = json.dumps(result.names)
        h5.attrs["motion_codes"] = json.dumps(result.MOTION_CODES)
        h5.attrs["spec"] = json.dumps(result.spec)
        h5.attrs["wall_time_s"] = result.wall_time_s

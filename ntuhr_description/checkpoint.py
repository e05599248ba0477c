"""The state node's crash-safe checkpoint of its estimate (pure: files and JSON, no rclpy).

A restarted state node would otherwise start the odometry again from the start pose,
wherever the robot stands: without a localiser ``/odom`` would then be off by everything the
robot had walked. So the node writes its estimator's state (:meth:`StateEstimator.state`)
every ``checkpoint_period_s`` of sim time to one file in the run's state directory, and a
node that starts reads it back.

* **Atomic**: written to a temporary file in the same directory, flushed, fsynced, then
  renamed over the old one (``os.replace``): a reader sees the old checkpoint or the new one,
  never half of one, whenever the writer is killed.
* **Sim-stamped**: the checkpoint carries the sim time of the estimate. :func:`usable` takes it
  only for the same time line and when it is recent: the first sensor sample of the new node
  is not older than the checkpoint (an older one means the simulation restarted: a new run,
  with the robot on its start pose) and not more than ``max_age_s`` of sim time newer (the
  robot may have walked meanwhile: that motion is lost, see docs/state.md).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path

from ntuhr_description.errors import DescriptionError

#: the format; a checkpoint of another version is not read
VERSION = 1
#: the file name in the state directory
FILE_NAME = "ntuhr_state.checkpoint.json"


class CheckpointError(DescriptionError, ValueError):
    """A checkpoint that cannot be used (unreadable, malformed, another run)."""


def write(path: str | os.PathLike, sim_time_ns: int, state: dict) -> None:
    """Write the checkpoint of ``state`` at ``sim_time_ns`` atomically to ``path``."""
    if not (isinstance(sim_time_ns, int) and sim_time_ns >= 0):
        raise ValueError(f"sim time {sim_time_ns!r} must be a non-negative integer of nanoseconds")
    path = Path(path)
    text = json.dumps({"version": VERSION, "sim_time_ns": sim_time_ns, "estimator": state}, allow_nan=False)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def read(path: str | os.PathLike) -> tuple[int, dict]:
    """(sim time [ns], estimator state) of the checkpoint at ``path``; CheckpointError when it
    is missing, unreadable or not a checkpoint of this version."""
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise CheckpointError(f"no checkpoint at {path}") from None
    except (OSError, ValueError) as exc:
        raise CheckpointError(f"checkpoint {path} unreadable: {exc}") from None
    if not isinstance(data, dict) or data.get("version") != VERSION:
        raise CheckpointError(f"checkpoint {path} is not of version {VERSION}")
    ns, state = data.get("sim_time_ns"), data.get("estimator")
    if not (isinstance(ns, int) and ns >= 0 and isinstance(state, dict)):
        raise CheckpointError(f"checkpoint {path} is malformed")
    return ns, state


def usable(checkpoint_ns: int, first_sample_ns: int, max_age_s: float) -> str | None:
    """Why a checkpoint taken at ``checkpoint_ns`` cannot continue at the first sample the new
    node sees (``first_sample_ns``), or None when it can."""
    if not (math.isfinite(max_age_s) and max_age_s >= 0):
        raise ValueError(f"max_age_s {max_age_s} must be finite and >= 0")
    if first_sample_ns < checkpoint_ns:
        return (f"taken at {checkpoint_ns * 1e-9:.2f} s of sim time, now {first_sample_ns * 1e-9:.2f} s: "
                "another simulation run")
    age = (first_sample_ns - checkpoint_ns) * 1e-9
    if age > max_age_s:
        return f"{age:.1f} s of sim time old (more than {max_age_s:g} s)"
    return None

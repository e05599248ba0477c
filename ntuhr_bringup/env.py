"""Runtime conventions every ntuhr process follows, with no rclpy import.

The stack exposes nothing beyond this machine by default:

* ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` keeps discovery traffic on 127.0.0.1;
* ``FASTRTPS_DEFAULT_PROFILES_FILE`` names the shipped profile
  (``config/fastdds_loopback.xml``) that whitelists 127.0.0.1, so Fast DDS opens no socket on
  an external interface either (``LOCALHOST`` alone still binds one there);
* ``AMENT_PREFIX_PATH`` points at the running interpreter's prefix (the venv is an ament
  prefix), so ``ament_index_python`` look-ups work.

Whatever the user set already is kept. ``NTUHR_MULTI_HOST=1`` switches the loopback
defaults off for multi-host use (discovery range and profile then come from the user or
from ROS's own defaults). ``ROS_DOMAIN_ID`` is always taken from the environment.
"""

from __future__ import annotations

import os
import sys
from collections.abc import MutableMapping
from pathlib import Path

LOOPBACK_PROFILE = Path(__file__).resolve().parent / "config" / "fastdds_loopback.xml"
#: the same without shared memory, for ntuhr's own supervisor participants
LOOPBACK_UDP_PROFILE = LOOPBACK_PROFILE.with_name("fastdds_loopback_udp.xml")
MULTI_HOST_VAR = "NTUHR_MULTI_HOST"


def multi_host_requested(environ: MutableMapping[str, str]) -> bool:
    return environ.get(MULTI_HOST_VAR, "").strip().lower() in {"1", "true", "yes", "on"}


def configure_environment(
    environ: MutableMapping[str, str] | None = None,
) -> MutableMapping[str, str]:
    """Apply the ntuhr defaults to ``environ`` (``os.environ`` by default) and return it.

    Call it before ``rclpy.init`` (the RMW reads these at participant creation) and pass
    the result to every child process.
    """
    env = os.environ if environ is None else environ
    if not multi_host_requested(env):
        env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        env.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(LOOPBACK_PROFILE))
    prefix = sys.prefix
    current = env.get("AMENT_PREFIX_PATH", "")
    if prefix not in current.split(os.pathsep):
        env["AMENT_PREFIX_PATH"] = os.pathsep.join(p for p in (prefix, current) if p)
    # Our nodes log through rclpy; line-buffer so that bringup's forwarded logs interleave.
    env.setdefault("PYTHONUNBUFFERED", "1")
    env.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
    return env


def child_environment(extra: dict[str, str] | None = None) -> dict[str, str]:
    """A copy of this process's environment with the defaults applied, for a child process."""
    env = dict(os.environ)
    if extra:
        env.update(extra)
    configure_environment(env)
    return env

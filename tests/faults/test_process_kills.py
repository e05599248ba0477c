"""Bringup and its children under signals: nothing outlives a bringup that is hung up on or
killed, and a node's own children die with it before it is restarted."""

from __future__ import annotations

import os
import re
import signal
import sys
from pathlib import Path

import psutil
import pytest

from tests.helpers import wait_for

pytestmark = [pytest.mark.faults, pytest.mark.integration]

NTUHR = [sys.executable, "-m", "ntuhr_bringup.cli"]


def _alive(procs: list[psutil.Process]) -> list[psutil.Process]:
    out = []
    for p in procs:
        try:
            if p.is_running() and p.status() != psutil.STATUS_ZOMBIE:
                out.append(p)
        except psutil.NoSuchProcess:
            pass
    return out


def _start_planner_bringup(processes, process_env, extra: list[str] = ()):
    proc = processes.start(NTUHR + ["bringup", "--only", "planner", "--duration", "120", *extra], process_env)
    lines: list[str] = []

    def up() -> bool:
        line = proc.stdout.readline()
        if line:
            lines.append(line)
        return "nodes up" in line

    wait_for(up, 90, "the bringup's status table", poll_s=0)
    if "--record" in extra:
        # something is flushed to the bag before the kill (the recorder flushes about once a second)
        from ntuhr_bringup.bag_recover import Recovery, _scan_mcap

        bag = Path(extra[list(extra).index("--record") + 1])

        def flushed() -> bool:
            for f in bag.glob("*.mcap"):
                _, messages = _scan_mcap(f, Recovery(bag, "mcap"))
                if next(messages, None) is not None:
                    return True
            return False

        wait_for(flushed, 60, "a first message flushed to the bag")
    children = psutil.Process(proc.pid).children(recursive=True)
    assert children, "".join(lines)
    return proc, children


def test_sighup_stops_the_bringup_and_every_child(processes, process_env):
    proc, children = _start_planner_bringup(processes, process_env)
    proc.send_signal(signal.SIGHUP)
    proc.wait(timeout=30)
    assert proc.returncode == 0
    wait_for(lambda: not _alive(children), 5, f"children gone, left: {_alive(children)}")


def test_a_bringup_killed_with_sigkill_leaves_no_process(processes, process_env, tmp_path):
    from ntuhr_bringup.bags import bag_info

    bag = tmp_path / "bag"
    proc, children = _start_planner_bringup(processes, process_env, ["--record", str(bag)])
    assert len(children) >= 2  # the planner and the recorder (and what they started)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=5)
    # the parent-death signal (SIGTERM) stops each child as a stop would: within its own grace
    wait_for(lambda: not _alive(children), 20, f"children gone, left: {_alive(children)}")
    # the recorder stopped cleanly: its bag is whole
    assert bag_info(bag)["message_count"] > 0


def test_a_dead_nodes_own_children_are_killed_before_it_is_restarted():
    """A node (here a stand-in process) that started a child of its own (the faces trainer)
    is SIGKILLed: the supervisor kills the rest of its process group before the restart."""
    from dataclasses import replace

    from ntuhr_bringup.bringup import Supervisor
    from ntuhr_bringup.config_schema import load_config

    script = (
        "import subprocess, sys, time\n"
        "c = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(120)'])\n"
        "print('grandchild', c.pid, flush=True)\n"
        "time.sleep(120)\n"
    )
    lines: list[str] = []
    sup = Supervisor(load_config(), [], extra_processes={"stand_in": [sys.executable, "-c", script]},
                     printer=lines.append)
    child = sup.children["stand_in"]
    child.spec = replace(child.spec, max_restarts=1, restart_backoff_s=30.0)
    try:
        sup._tick()  # starts it
        wait_for(lambda: any("grandchild" in ln for ln in lines), 20, "the stand-in's child")
        grandchild = psutil.Process(int(re.search(r"grandchild (\d+)", "\n".join(lines)).group(1)))
        os.kill(child.pid, signal.SIGKILL)
        wait_for(lambda: (sup._tick(), child.state == "restarting")[1], 10, "the restart to be planned")
        assert not _alive([grandchild]), "the dead node's child outlived it"
        assert any("exited with code -9: restarting" in ln for ln in lines)
    finally:
        sup.shutdown()

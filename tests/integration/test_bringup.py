"""``ntuhr bringup`` as a user runs it: real processes, bounded waits, no leftovers."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time

import psutil
import pytest

from ntuhr_bringup.shm import stale_shm_files
from tests.helpers import wait_for

pytestmark = pytest.mark.integration

NTUHR = [sys.executable, "-m", "ntuhr_bringup.cli"]
NODE = "planner"  # light to start, no simulation needed


class Output:
    """Collects a process's output lines in a thread, so a test can wait on a line."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.lines: list[str] = []
        self._t = threading.Thread(target=self._read, args=(proc,), daemon=True)
        self._t.start()

    def _read(self, proc):
        for line in proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def text(self) -> str:
        return "\n".join(self.lines)

    def wait_line(self, pattern: str, timeout_s: float) -> re.Match:
        rx = re.compile(pattern)
        found: list[re.Match] = []

        def seen() -> bool:
            for line in list(self.lines):
                m = rx.search(line)
                if m:
                    found.append(m)
                    return True
            return False

        wait_for(seen, timeout_s, f"a line matching {pattern!r}; got:\n{self.text()[-3000:]}")
        return found[0]


def _descendants(pid: int) -> list[psutil.Process]:
    try:
        return psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []


def test_bad_configs_fail_with_one_line_and_start_nothing(tmp_path, process_env):
    cases = {
        "nodes: {nosuch: {enabled: true}}": "nodes.nosuch: unknown node",
        "nodes: {planner: {max_restarts: many}}": "nodes.planner.max_restarts: expected int, got string",
        "nodes: {planner: {parameters: {no_such_param: 1}}}": "nodes.planner.parameters.no_such_param: unknown parameter",
        "startup_timeout_s: [1]": "startup_timeout_s: expected float, got list",
        "nodes: {planner: [1, 2]}": "nodes.planner: expected a mapping",
        "nodes: {planner: {enabled: yes, parameters: {use_sim_time: 3}}}": "use_sim_time: expected bool",
        ": : :": "is not valid YAML",
    }
    for text, message in cases.items():
        cfg = tmp_path / "bad.yaml"
        cfg.write_text(text)
        res = subprocess.run(NTUHR + ["bringup", "--config", str(cfg)], env=process_env, capture_output=True, text=True, timeout=60)
        assert res.returncode == 2, (text, res.stdout, res.stderr)
        assert message in res.stderr and res.stderr.strip().count("\n") == 0, (text, res.stderr)
        assert "[bringup]" not in res.stdout  # nothing was started
    res = subprocess.run(NTUHR + ["bringup", "--config", str(tmp_path / "missing.yaml")], env=process_env, capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "does not exist" in res.stderr
    res = subprocess.run(NTUHR + ["bringup", "--only", "nosuch"], env=process_env, capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "--only nosuch: unknown node" in res.stderr


def test_a_typed_parameter_of_the_wrong_type_is_rejected(tmp_path, process_env):
    from ntuhr_bringup.config_schema import load_config

    params = load_config().nodes[NODE].parameters
    typed = {k: v for k, v in params.items() if isinstance(v, (int, float, bool)) and not isinstance(v, bool)}
    assert typed, f"{NODE} declares no numeric parameter to test with"
    key = sorted(typed)[0]
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(f"nodes: {{{NODE}: {{parameters: {{{key}: not-a-number}}}}}}")
    res = subprocess.run(NTUHR + ["bringup", "--config", str(cfg)], env=process_env, capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and f"nodes.{NODE}.parameters.{key}: expected" in res.stderr


def _mapped_shm(pids: list[int]) -> set[str]:
    """Fast DDS shared-memory files that these processes have mapped."""
    names = set()
    for pid in pids:
        try:
            with open(f"/proc/{pid}/maps") as fh:
                names |= {line.split("/dev/shm/")[1].split()[0] for line in fh if "/dev/shm/fastrtps" in line}
        except OSError:
            pass
    return names


def test_bringup_runs_reports_restarts_and_stops_clean(processes, process_env, tmp_path):
    cfg = tmp_path / "fast.yaml"
    cfg.write_text(f"nodes: {{{NODE}: {{restart_backoff_s: 0.2}}}}\n")
    proc = processes.start(NTUHR + ["bringup", "--only", NODE, "--config", str(cfg), "--duration", "60"], process_env)
    out = Output(proc)
    out.wait_line(r"1/1 nodes up", 60)
    m = out.wait_line(rf"^{NODE}\s+\S+\s+(\d+)\s+up", 5)
    pid = int(m.group(1))
    # the segments the node we are about to kill uses: a SIGKILL leaves them behind
    ours = _mapped_shm([pid])
    os.kill(pid, signal.SIGKILL)  # a crash mid-run
    out.wait_line(rf"{NODE} exited with code -9: restarting in 0.2 s \(restart 1/3\)", 20)
    out.wait_line(rf"{NODE} is up again \(pid (\d+)\)", 60)
    new_pid = int(re.search(rf"{NODE} is up again \(pid (\d+)\)", out.text()).group(1))
    assert new_pid != pid and psutil.pid_exists(new_pid)
    children = _descendants(proc.pid)
    ours |= _mapped_shm([c.pid for c in children])
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=15)
    assert proc.returncode == 0, out.text()[-3000:]
    assert time.monotonic() - t0 < 10.5
    time.sleep(0.2)
    alive = [c for c in children if c.is_running() and c.status() != psutil.STATUS_ZOMBIE]
    assert not alive, f"orphans left: {alive}"
    # every segment bringup's nodes used is gone, or still used by another live process (a
    # port segment is shared by every participant on the port, other test runs' too): none
    # is left behind unused (other programs' files are not ours to judge)
    leftovers = {p.name for p in stale_shm_files()} & ours
    assert not leftovers, (leftovers, sorted(ours), out.text()[-800:])


def test_duration_ends_the_bringup_with_exit_0(processes, process_env):
    proc = processes.start(NTUHR + ["bringup", "--only", NODE, "--duration", "15"], process_env)
    out = Output(proc)
    proc.wait(timeout=60)
    assert proc.returncode == 0, out.text()[-3000:]
    text = out.text()
    assert "1/1 nodes up" in text and "--duration 15 s reached: stopping" in text
    assert not _descendants(proc.pid)


def test_a_required_node_that_refuses_its_parameters_fails_the_bringup_unrestarted(processes, process_env, tmp_path):
    from ntuhr_bringup.config_schema import load_config

    # values in their ranges (the schema passes them) that the node's config rejects: it exits
    # 2 at start, and would every time, so bringup does not restart it
    bad = {"planner": ("step_max1_m", 0.09)}[NODE]  # longer than step_max2_m 0.08
    assert bad[0] in load_config().nodes[NODE].parameters
    cfg = tmp_path / "crashy.yaml"
    cfg.write_text(
        f"nodes: {{{NODE}: {{restart_backoff_s: 0.1, max_restarts: 2, parameters: {{{bad[0]}: {bad[1]}}}}}}}\n"
    )
    proc = processes.start(NTUHR + ["bringup", "--only", NODE, "--config", str(cfg), "--duration", "60"], process_env)
    out = Output(proc)
    proc.wait(timeout=90)
    text = out.text()
    assert proc.returncode == 1, text[-3000:]
    assert "exited with code 2 (bad parameters: " in text and "L_max1 < L_max2" in text and "not restarting" in text
    assert "restarting in" not in text
    assert f"required node {NODE} could not be kept up" in text

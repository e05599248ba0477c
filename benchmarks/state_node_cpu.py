"""The state node's CPU per simulated second, against a reference tree in the same run.

The senses of a walk in the PyBullet simulation (the simulation node's physics, default
sensors; 1 s standing, then 0.06 m steps at 0.4 s) are recorded once at the simulation
node's rates (``/imu`` 200 Hz, ``/joint_states`` and both sole wrenches 100 Hz), serialised
as DDS carries them. Each measurement is a fresh process that builds ``ntuhr_state`` with its
default parameters (and a run's state directory: the checkpoint is written as under bringup),
then, for every message in stamp order, deserialises it and calls the node's callback for
that topic, as its executor would; the node publishes ``/odom``, ``/tf`` (odom -> base_link
and every movable joint) and ``/diagnostics`` as it does in the stack. CPU time of the process
(``time.process_time``) over the whole stream, divided by the simulated seconds it covers.

Not measured: the executor's own wait/take cycle (rclpy's take returns the bytes or the
message it deserialised: the deserialisation is measured, the take is not) and DDS's receive threads (the same for
every version of the node's code). The reference is the node's code at ``--ref`` (a commit:
its tree is exported with ``git archive``), run in the same session, interleaved with this
tree's runs (ABAB...), so both see the same machine load.

Usage: ``python benchmarks/state_node_cpu.py --ref COMMIT [--seconds 8] [--rounds 3] [--profile] [--name NAME]``
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))


def record_stream(seconds: float, path: Path) -> None:
    """The senses of ``seconds`` of a simulated walk, serialised, to ``path`` (pickle-free npz)."""
    import numpy as np
    from geometry_msgs.msg import WrenchStamped
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Imu, JointState

    from ntuhr_bringup.conversions import ns_to_stamp
    from ntuhr_description.sim_cli import SimWalker, WorldSpec, build_simulation
    from ntuhr_description.walking import WalkingController, scripted_footsteps

    sim = build_simulation(WorldSpec(sim_kwargs={"solver_iterations": 30}))
    try:
        ctrl = WalkingController(sim.model)
        walker = SimWalker(sim, ctrl, feedback="estimated")
        sim.step(100)
        n_ticks = int(seconds / 0.005)
        steps = scripted_footsteps(ctrl.feet, int(seconds / 0.4) + 2, length_m=0.06)
        topics, stamps, blobs = [], [], []
        for k in range(n_ticks):
            if k == 200:
                ctrl.walk(steps)
            walker.tick()
            r = walker.reading
            ns = int(round(r.time_s * 1e9))
            stamp = ns_to_stamp(ns)
            imu = Imu()
            imu.header.stamp, imu.header.frame_id = stamp, r.imu.frame
            imu.orientation_covariance[0] = -1.0
            g, a = r.imu.angular_velocity, r.imu.linear_acceleration
            imu.angular_velocity.x, imu.angular_velocity.y, imu.angular_velocity.z = (float(v) for v in g)
            imu.linear_acceleration.x, imu.linear_acceleration.y, imu.linear_acceleration.z = (float(v) for v in a)
            topics.append("/imu")
            stamps.append(ns)
            blobs.append(serialize_message(imu))
            if k % 2 == 0:
                js = JointState()
                js.header.stamp = stamp
                js.name = list(r.joint_names)
                js.position, js.velocity, js.effort = r.q.tolist(), r.dq.tolist(), r.effort.tolist()
                topics.append("/joint_states")
                stamps.append(ns)
                blobs.append(serialize_message(js))
                for side, w in r.wrenches.items():
                    wm = WrenchStamped()
                    wm.header.stamp = stamp
                    wm.header.frame_id = sim.model.leg(side).sole_link
                    wm.wrench.force.x, wm.wrench.force.y, wm.wrench.force.z = (float(v) for v in w.force)
                    wm.wrench.torque.x, wm.wrench.torque.y, wm.wrench.torque.z = (float(v) for v in w.torque)
                    topics.append(f"/{side[0]}_sole/wrench")
                    stamps.append(ns)
                    blobs.append(serialize_message(wm))
    finally:
        sim.close()
    lengths = np.array([len(b) for b in blobs], dtype=np.int64)
    np.savez(path, topics=np.array(topics), stamps=np.array(stamps, dtype=np.int64), lengths=lengths,
             data=np.frombuffer(b"".join(blobs), dtype=np.uint8), seconds=float(seconds))


def measure(stream: Path, profile: bool) -> dict:
    """One measurement in this process (the tree on sys.path is the one measured)."""
    import numpy as np
    import rclpy
    from rclpy.serialization import deserialize_message

    from ntuhr_description.state_node import StateNode

    z = np.load(stream)
    topics, lengths, data = z["topics"], z["lengths"], z["data"].tobytes()
    offsets = np.concatenate([[0], np.cumsum(lengths)])
    blobs = [data[offsets[i]:offsets[i + 1]] for i in range(len(lengths))]
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = StateNode(context=ctx)
    # what the executor does with each message: the subscription's callback, given the bytes
    # (a raw subscription) or the message rclpy deserialises from them
    subs = {sub.topic_name: sub for sub in node.subscriptions}
    calls = {t: (None if subs[t].raw else subs[t].msg_type, subs[t].callback)
             for t in ("/imu", "/joint_states", "/l_sole/wrench", "/r_sole/wrench")}
    plan = [calls[str(t)] for t in topics]
    prof = None
    if profile:
        import cProfile

        prof = cProfile.Profile()
        prof.enable()
    c0, w0 = time.process_time(), time.perf_counter()
    for (cls, cb), blob in zip(plan, blobs, strict=True):
        cb(blob if cls is None else deserialize_message(blob, cls))
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    if prof is not None:
        import io
        import pstats

        prof.disable()
        s = io.StringIO()
        pstats.Stats(prof, stream=s).sort_stats("tottime").print_stats(25)
        sys.stderr.write(s.getvalue())
    sim_s = (int(z["stamps"][-1]) - int(z["stamps"][0])) * 1e-9
    est = node.est.estimate()
    out = {"cpu_s": cpu, "wall_s": wall, "sim_s": sim_s, "cpu_per_sim_s": cpu / sim_s, "messages": len(blobs),
           "final_xy": [float(est.base_pose[0, 3]), float(est.base_pose[1, 3])] if est is not None else None}
    node.destroy_node()
    rclpy.shutdown(context=ctx)
    return out


def serve(stream: Path) -> dict:
    """The node as bringup runs it (``run_node``'s executor, over DDS) until every message of
    the stream is in: its process CPU from the first sense received to the last, the
    executor's cycle included."""
    import signal
    import threading

    import numpy as np
    import rclpy
    from rclpy.executors import ExternalShutdownException

    from ntuhr_bringup.runtime import make_executor
    from ntuhr_description.state_node import StateNode

    ctx = rclpy.Context()
    rclpy.init(context=ctx, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = StateNode(context=ctx)
    marks: dict[str, float] = {}
    count = [0]
    def counted(cb):
        def run(msg):
            if not count[0]:
                marks["first"] = time.process_time()
            count[0] += 1
            cb(msg)
            marks["last"] = time.process_time()
        return run

    batch = getattr(node, "_senses", None)
    if batch is not None and hasattr(batch, "wrap"):  # the senses served as a RawBatch
        batch.wrap(counted)
    else:
        for sub in node.subscriptions:
            if sub.topic_name in ("/imu", "/joint_states", "/l_sole/wrench", "/r_sole/wrench"):
                sub.callback = counted(sub.callback)
    ex = make_executor(context=ctx)
    ex.add_node(node)
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    total = len(np.load(stream)["lengths"])
    print("ready", flush=True)
    quiet_since = time.monotonic()
    try:
        # until every message is in (or nothing came for 20 s: what DDS dropped is reported)
        while not stop.is_set() and count[0] < total and time.monotonic() - quiet_since < 20:
            before = count[0]
            ex.spin_once(timeout_sec=0.1)
            if count[0] != before:
                quiet_since = time.monotonic()
    except ExternalShutdownException:
        pass
    est = node.est.estimate()
    out = {"received": count[0], "cpu_s": marks.get("last", 0.0) - marks.get("first", 0.0),
           # messages the node's RawBatch took itself, without an executor wake-up each
           "taken_by_batch": int(getattr(batch, "taken", 0)),
           "final_xy": [float(est.base_pose[0, 3]), float(est.base_pose[1, 3])] if est is not None else None}
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown(context=ctx)
    return out


def _served(tree: Path, stream: Path, state_dir: str) -> dict:
    """One over-DDS measurement: the node in a child process on ``tree``, the stream published
    from this process at the pace of its stamps."""
    import numpy as np
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import Imu, JointState

    from ntuhr_bringup.runtime import QOS_STREAM

    env = dict(os.environ, PYTHONPATH=str(tree), NTUHR_STATE_DIR=state_dir)
    child = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--serve", str(stream)], env=env,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "ready"
        z = np.load(stream)
        topics, stamps, lengths, data = z["topics"], z["stamps"], z["lengths"], z["data"].tobytes()
        offsets = np.concatenate([[0], np.cumsum(lengths)])
        ctx = rclpy.Context()
        rclpy.init(context=ctx)
        node = rclpy.create_node("state_cpu_player", context=ctx)
        types = {"/imu": Imu, "/joint_states": JointState, "/l_sole/wrench": WrenchStamped, "/r_sole/wrench": WrenchStamped}
        pubs = {t: node.create_publisher(c, t, QOS_STREAM) for t, c in types.items()}
        deadline = time.monotonic() + 30
        while not all(p.get_subscription_count() > 0 for p in pubs.values()):
            if time.monotonic() > deadline:
                raise RuntimeError("the state node did not subscribe")
            time.sleep(0.05)
        time.sleep(1.0)  # both sides matched
        t0, s0 = time.monotonic(), int(stamps[0])
        for i in range(len(lengths)):
            due = t0 + (int(stamps[i]) - s0) * 1e-9
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            pubs[str(topics[i])].publish(data[offsets[i]:offsets[i + 1]])
        for p in pubs.values():
            p.wait_for_all_acked(rclpy.duration.Duration(seconds=10))
        out, err = child.communicate(timeout=120)
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    finally:
        if child.poll() is None:
            child.kill()
    if child.returncode != 0:
        raise RuntimeError(f"served node on {tree} failed:\n{err[-3000:]}")
    res = json.loads(out.strip().splitlines()[-1])
    sim_s = (int(stamps[-1]) - int(stamps[0])) * 1e-9
    # scaled to the whole stream when DDS dropped some (a loaded machine): CPU per message served
    res.update(sim_s=sim_s, messages=int(len(lengths)),
               cpu_per_sim_s=res["cpu_s"] / max(res["received"], 1) * len(lengths) / sim_s)
    return res


def _child(tree: Path, stream: Path, profile: bool, state_dir: str) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), NTUHR_STATE_DIR=state_dir)
    cmd = [sys.executable, str(Path(__file__).resolve()), "--measure", str(stream)] + (["--profile"] if profile else [])
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)
    if res.returncode != 0:
        raise RuntimeError(f"measurement in {tree} failed:\n{res.stderr[-3000:]}")
    if profile:
        sys.stderr.write(f"--- profile of {tree}\n{res.stderr}\n")
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ref", help="the reference commit (its state node is measured in the same run)")
    ap.add_argument("--seconds", type=float, default=8.0, help="simulated seconds of the stream")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved measurements of each tree")
    ap.add_argument("--name", default="state_node_cpu", help="results file name")
    ap.add_argument("--profile", action="store_true", help="print a cProfile of each tree's first round on stderr")
    ap.add_argument("--measure", help=argparse.SUPPRESS)
    ap.add_argument("--serve", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.measure:
        print(json.dumps(measure(Path(args.measure), args.profile)))
        return 0
    if args.serve:
        print(json.dumps(serve(Path(args.serve))))
        return 0
    if not args.ref:
        print("state_node_cpu: --ref COMMIT is needed (the reference measured in the same run)", file=sys.stderr)
        return 2
    from common import emit, summary

    with tempfile.TemporaryDirectory(prefix="ntuhr-state-cpu-") as tmp:
        tmp = Path(tmp)
        ref_tree = tmp / "ref"
        ref_tree.mkdir()
        archive = subprocess.run(["git", "archive", args.ref], cwd=ROOT, capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(ref_tree)], input=archive, check=True)
        stream = tmp / "stream.npz"
        t0 = time.perf_counter()
        record_stream(args.seconds, stream)
        sys.stderr.write(f"stream recorded in {time.perf_counter() - t0:.1f} s\n")
        runs: dict[str, list[dict]] = {"reference": [], "this_tree": []}
        served: dict[str, list[dict]] = {"reference": [], "this_tree": []}
        for i in range(args.rounds):
            for name, tree in (("reference", ref_tree), ("this_tree", ROOT)):
                state_dir = tmp / f"state-{name}-{i}"
                state_dir.mkdir()
                runs[name].append(_child(tree, stream, args.profile and i == 0, str(state_dir)))
                sys.stderr.write(f"{name} round {i}: {runs[name][-1]['cpu_per_sim_s'] * 100:.1f} % of a core\n")
                (state_dir / "dds").mkdir()
                served[name].append(_served(tree, stream, str(state_dir / "dds")))
                sys.stderr.write(f"{name} round {i} over DDS: {served[name][-1]['cpu_per_sim_s'] * 100:.1f} % of a core, "
                                 f"{served[name][-1]['received']} of {served[name][-1]['messages']} received\n")
    ref = summary(r["cpu_per_sim_s"] for r in runs["reference"])
    new = summary(r["cpu_per_sim_s"] for r in runs["this_tree"])
    result = {
        "what": "ntuhr_state CPU seconds per simulated second on a recorded walk's senses (/imu 200 Hz, "
                "/joint_states and sole wrenches 100 Hz), deserialised and handed to the node's callbacks "
                "in stamp order; reference = the node at --ref, interleaved in the same run",
        "ref": args.ref, "seconds": args.seconds, "rounds": args.rounds,
        "reference_cpu_per_sim_s": ref, "this_tree_cpu_per_sim_s": new,
        "ratio_median": new["median"] / ref["median"],
        "over_dds": {
            "what": "the same stream published over DDS at the pace of its stamps (real time) to the node spinning "
                    "in run_node's executor in its own process; process CPU from its first sense to its last, "
                    "scaled to the whole stream when DDS dropped messages (CPU per message served)",
            "reference_cpu_per_sim_s": summary(r["cpu_per_sim_s"] for r in served["reference"]),
            "this_tree_cpu_per_sim_s": summary(r["cpu_per_sim_s"] for r in served["this_tree"]),
            "ratio_median": (summary(r["cpu_per_sim_s"] for r in served["this_tree"])["median"]
                             / summary(r["cpu_per_sim_s"] for r in served["reference"])["median"]),
            "runs": served,
        },
        "same_estimate": all(r["final_xy"] == runs["reference"][0]["final_xy"] for r in runs["this_tree"]),
        "final_xy": {k: v[0]["final_xy"] for k, v in runs.items()},
        "runs": runs,
    }
    emit(result, name=args.name)
    return 0


if __name__ == "__main__":
    sys.exit(main())

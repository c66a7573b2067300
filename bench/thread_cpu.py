"""Where one robot's processes spend their CPU, thread by thread, in a running fleet of real processes.

Starts a scenario as ``fleet up`` does (``FleetRun``: router, simulated fleet, and per robot an agent, a bridge and a
guard, or with ``--together`` a ``triform robot`` process and a guard), waits ``--settle`` s, then over ``--window``
s reads, for each thread of the named robot's agent and bridge processes, its CPU (user + system time from
``/proc/PID/task/TID/stat``, as % of one core) and its wakeups (voluntary context switches per second from
``.../status``). Zenoh's own threads carry their names (``rx-0``, ``tx-0``, ``app-0``, ``net-0``); the Python
threads are named from a ``py-spy record`` of the same window (when py-spy is installed): the thread's own name, and
for zenoh-python's callback threads (``Thread-N (pyo3-closure)``) the callback seen most often in its samples (which
subscription it serves), with the share of its samples in the project's Python code at all (the rest is inside
zenoh-python's native code, which also waits there for the interpreter's lock).

With ``--floor`` the same window also measures the baseline under the agent's CPU: a bare zenoh-python session (a
process of its own, on the fleet's router) that subscribes to exactly the key expressions the robot's agent
listens on, so it receives the same samples, takes each one's payload and key into Python as the runtime does and
nothing else, and puts two payloads of a command's and a relative position's size for each control point (on keys
no process follows). Once with Zenoh's default thread pools and once with one worker per pool (``ZENOH_RUNTIME``).
The agent's CPU over that floor's is the share the project's own work can still save.

    PYTHONPATH=. .venv/bin/python bench/thread_cpu.py fig3-hexagon-scattered --robot tb3_0 --together \\
        --out docs/runtime/thread-cpu-together.json
    PYTHONPATH=. .venv/bin/python bench/thread_cpu.py fig3-hexagon-scattered --robot tb3_0 --floor \\
        --out docs/runtime/thread-cpu-floor.json
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fleet_scale import cpu_s

from agent import keys
from agent.node import LocalView
from simfleet.launch.cli import resolve_run
from simfleet.launch.fleet import FleetRun, RunOptions

CLK_TCK = os.sysconf("SC_CLK_TCK")
FLOORS = ("default pools", "one worker per pool")
PROJECT = ("agent/", "bridge/", "simfleet/")


FLOOR = r"""
import json, sys, time, zenoh
cfg, pose, sources = json.loads(sys.argv[1]), sys.argv[2], json.loads(sys.argv[3])
s = zenoh.open(zenoh.Config.from_json5(json.dumps(cfg)))
kw = dict(encoding=zenoh.Encoding.APPLICATION_CDR, congestion_control=zenoh.CongestionControl.BLOCK,
          reliability=zenoh.Reliability.RELIABLE, express=True)
out_u, out_rel = s.declare_publisher("floor/u", **kw), s.declare_publisher("floor/rel", **kw)
def taken(x):
    return x.payload.to_bytes(), str(x.key_expr), time.monotonic_ns()
def on_pose(x):
    taken(x)
    out_u.put(bytes(80))
    out_rel.put(bytes(120))
subs = [s.declare_subscriber(pose, on_pose)] + [s.declare_subscriber(k, taken) for k in sources]
print("ready", flush=True)
sys.stdin.read()
"""
ONE_WORKER = "(" + ", ".join(f"{pool}: (worker_threads: 1)" for pool in ("app", "acc", "tx", "rx", "net")) + ")"


def start_floor(run: FleetRun, robot: str, one_worker: bool) -> subprocess.Popen[str]:
    """A bare session receiving what ``robot``'s agent receives (see the module docstring); ready when returned."""
    from agent.zconfig import config_dict

    view = LocalView.from_fleet(run.fleet, robot)
    cfg = config_dict("client", connect=[run.router])
    env = dict(os.environ, ZENOH_RUNTIME=ONE_WORKER) if one_worker else None
    sources = [*view.relative_keys, keys.leader(view.fleet), keys.shape(view.fleet)]
    args = [sys.executable, "-c", FLOOR, json.dumps(cfg), keys.pose(view.fleet, robot), json.dumps(sources)]
    p = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
    assert p.stdout is not None
    if p.stdout.readline().strip() != "ready":
        raise SystemExit(f"the floor session did not start (exit {p.wait()})")
    return p


def process_cpu(pid: int) -> float:
    """CPU seconds (user + system) of ``pid`` so far, which must still run."""
    cpu = cpu_s(pid)
    if cpu is None:
        raise SystemExit(f"process {pid} ended while measured")
    return cpu


def threads_of(pid: int) -> dict[int, tuple[str, int, int]]:
    """Each thread of ``pid``: (name, CPU ticks, voluntary context switches)."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            stat = Path(f"/proc/{pid}/task/{tid}/stat").read_text()
            name = Path(f"/proc/{pid}/task/{tid}/comm").read_text().strip()
            status = Path(f"/proc/{pid}/task/{tid}/status").read_text()
        except OSError:
            continue  # ended meanwhile
        fields = stat.rsplit(")", 1)[1].split()
        switches = next(int(line.split()[1]) for line in status.splitlines() if line.startswith("voluntary_ctxt"))
        out[int(tid)] = (name, int(fields[11]) + int(fields[12]), switches)
    return out


def py_spy() -> str | None:
    here = Path(sys.executable).with_name("py-spy")
    return str(here) if here.exists() else shutil.which("py-spy")


def record(spy: str, pid: int, seconds: float, path: Path) -> subprocess.Popen[bytes]:
    """``py-spy record`` of ``pid`` for ``seconds``, raw stacks per thread, into ``path`` (started, not waited)."""
    args = ["record", "--pid", str(pid), "--duration", str(max(1, round(seconds))), "--rate", "500", "--threads"]
    return subprocess.Popen(
        [spy, *args, "--nonblocking", "--format", "raw", "-o", str(path)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def labels(path: Path) -> dict[int, dict[str, Any]]:
    """Per thread id of a raw py-spy record: its name, the project function most often on its stacks, and the share
    of its samples with a project frame on them."""
    names: dict[int, str] = {}
    total: collections.Counter[int] = collections.Counter()
    ours: collections.Counter[int] = collections.Counter()
    funcs: dict[int, collections.Counter[str]] = collections.defaultdict(collections.Counter)
    if not path.exists():
        return {}
    for line in path.read_text().splitlines():
        stack, _, count = line.rpartition(" ")
        frames = stack.split(";")
        head = frames[0]  # 'thread (TID): NAME'
        if not head.startswith("thread (") or not count.isdigit():
            continue
        tid = int(head[len("thread (") : head.index(")")])
        names[tid] = head.split(": ", 1)[1] if ": " in head else head
        n = int(count)
        total[tid] += n
        mine = [f for f in frames[1:] if any(f"({p}" in f for p in PROJECT)]
        if mine:
            ours[tid] += n
            entry = [f for f in mine if "(agent/transport.py" not in f] or mine
            funcs[tid][entry[0].split(" (")[0]] += n  # the callback the subscription calls
    return {
        tid: {
            "name": names[tid],
            "busiest": funcs[tid].most_common(1)[0][0] if funcs[tid] else None,
            "project_share": ours[tid] / total[tid] if total[tid] else 0.0,
        }
        for tid in total
    }


def measure(
    run: FleetRun, process: str, window_s: float, tmp: Path, beside: dict[str, int] | None = None
) -> list[dict[str, Any]]:
    """Per thread of ``process`` over ``window_s``; each process of ``beside`` (name: pid) adds one row of its
    whole CPU over the same window, with ``"beside": True``."""
    p = run.procs.procs[process]
    assert p.pid is not None
    spy = py_spy()
    rec = None if spy is None else record(spy, p.pid, window_s, tmp / f"{process}.txt")
    others = {name: process_cpu(pid) for name, pid in (beside or {}).items()}
    t0, a = time.monotonic(), threads_of(p.pid)
    run.wait_until(lambda: False, window_s)
    t1, b = time.monotonic(), threads_of(p.pid)
    others = {name: process_cpu(pid) - others[name] for name, pid in (beside or {}).items()}
    if rec is not None:
        rec.wait(timeout=window_s + 30)
    named = labels(tmp / f"{process}.txt")
    span = t1 - t0
    rows = []
    for tid, (name, ticks, switches) in b.items():
        if tid not in a:
            continue
        info = named.get(tid, {})
        if "pyo3" not in info.get("name", ""):  # a thread of the project's own: its name says what it serves
            info = {"name": info["name"]} if "name" in info else {}
        rows.append({
            "tid": tid,
            "thread": info.get("name", name),
            "serves": info.get("busiest"),
            "project_share": info.get("project_share"),
            "cpu_pct": 100.0 * (ticks - a[tid][1]) / CLK_TCK / span,
            "wakeups_per_s": (switches - a[tid][2]) / span,
        })  # fmt: skip
    rows.sort(key=lambda r: -r["cpu_pct"])
    rows += [{"thread": name, "beside": True, "cpu_pct": 100.0 * cpu / (t1 - t0)} for name, cpu in others.items()]
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", help="a scenario or fleet file, as for fleet up")
    ap.add_argument("--robot", default="tb3_0")
    ap.add_argument("--together", action="store_true", help="the robot's agent and bridge in one process")
    ap.add_argument("--settle", type=float, default=8.0, help="seconds between every process up and measurement")
    ap.add_argument("--window", type=float, default=15.0, help="seconds measured")
    ap.add_argument("--floor", action="store_true", help="also the bare sessions that receive what the agent does")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    fleet, _ = resolve_run(args.scenario)
    processes = [f"robot-{args.robot}"] if args.together else [f"agent-{args.robot}", f"bridge-{args.robot}"]
    load0 = os.getloadavg()[0]
    tmp = Path(f"runs/thread-cpu-{os.getpid()}")
    tmp.mkdir(parents=True, exist_ok=True)
    result: dict[str, Any] = {"command": sys.argv, "robot": args.robot, "together": args.together, "processes": {}}
    floors: dict[str, subprocess.Popen[str]] = {}
    with FleetRun(fleet, tmp / "run", RunOptions(record=False, together=args.together)) as run:
        try:
            if args.floor:
                floors = {f"floor, {k}": start_floor(run, args.robot, k == "one worker per pool") for k in FLOORS}
            run.wait_until(lambda: False, args.settle)
            for name in processes:  # one at a time: py-spy pauses nothing (--nonblocking) but takes a core's share
                agent = name.startswith("agent-")  # the floor is an agent's, not a robot process's
                beside = {k: f.pid for k, f in floors.items()} if agent else None
                result["processes"][name] = measure(run, name, args.window, tmp, beside)
        finally:
            for f in floors.values():
                f.kill()
                f.wait()
        run.finish()
    result["load_avg_1min"] = [load0, os.getloadavg()[0]]
    for name, rows in result["processes"].items():
        total = sum(r["cpu_pct"] for r in rows if not r.get("beside"))
        result.setdefault("totals", {})[name] = total
        print(f"{name}: {total:.2f}% of a core")
        for r in rows:
            if r.get("beside"):
                print(f"  beside it, {r['thread']}: {r['cpu_pct']:.2f}% of a core (x{total / r['cpu_pct']:.2f})")
                continue
            if r["cpu_pct"] >= 0.05:
                serves = f"  serves {r['serves']}" if r["serves"] else ""
                share = (
                    ""
                    if r["project_share"] is None
                    else f", {100 * r['project_share']:.0f}% of samples in project code"
                )
                print(f"  {r['cpu_pct']:6.2f}%  {r['wakeups_per_s']:7.1f} wakeups/s  {r['thread']}{serves}{share}")
    if args.out is not None:
        args.out.write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

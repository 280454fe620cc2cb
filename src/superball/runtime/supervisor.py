"""The supervisor: opens the bus's router, starts every node as its own process, runs the clock and the fault
schedule, and stops every process it started, on a normal end, on Ctrl-C, and when it crashes (each child asks the
kernel to kill it when its parent dies).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

from tqdm import tqdm

from superball.errors import UserError
from superball.model import get_robot
from superball.parallel import die_with_parent
from superball.runtime import messages as m
from superball.runtime.bus import Node, open_session
from superball.runtime.nodes import end_cap_motors, radio_for
from superball.runtime.spec import RuntimeSpec

#: seconds the nodes get to start (imports, the controller's set-up) before the run is refused
START_TIMEOUT = 180.0
#: seconds the nodes get to write their statistics and exit after STOPPING
STOP_TIMEOUT = 15.0


def free_endpoint() -> str:
    """A TCP endpoint on loopback with a port that is free now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


class Supervisor:
    """Runs one :class:`RuntimeSpec`: ``listen`` is the router's endpoint (None: a free loopback port), ``connect``
    further routers to join (another machine's)."""

    def __init__(self, spec: RuntimeSpec, listen: str | None = None, connect: tuple[str, ...] = (),
                 plant: str = "sim", progress: bool = True):  # fmt: skip
        self.listen = listen or free_endpoint()
        local = self.listen.replace("0.0.0.0", "127.0.0.1")
        self.spec = replace(spec, connect=[local])
        self.extra_connect, self.plant, self.progress = list(connect), plant, progress
        self.robot = get_robot(spec.robot)
        self.out = Path(spec.out)
        self.procs: dict[str, subprocess.Popen] = {}
        self.incarnations: dict[str, int] = {}
        self.roles: dict[str, str] = {}
        self.events: list[dict] = []
        self.exits: dict[str, list[int]] = {}
        self.crashed: dict[str, int] = {}
        self._logs: list = []

    # ---- processes ---------------------------------------------------------------------------------------------
    def nodes(self) -> dict[str, str]:
        """name -> role of every node this machine starts."""
        out = {"recorder": "recorder", "controller": "controller"}
        if self.spec.estimator is not None:
            out["estimator"] = "estimator"
        if self.plant == "sim":
            out["plant"] = "plant"
            out.update({n: "endcap" for n in self.robot.node_names})
        return out

    def spawn(self, name: str, role: str) -> None:
        k = self.incarnations.get(name, -1) + 1
        self.incarnations[name], self.roles[name] = k, role
        logs = self.out / "logs"
        logs.mkdir(parents=True, exist_ok=True)
        log = open(logs / (f"{name}.log" if not k else f"{name}.{k}.log"), "w")
        self._logs.append(log)
        env = {**os.environ, "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
               "MKL_NUM_THREADS": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
               "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"}  # fmt: skip
        cmd = [sys.executable, "-m", "superball.runtime.node", role, name, str(self.out / "runtime.json"), str(k)]
        self.procs[name] = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env,
                                            preexec_fn=die_with_parent)  # fmt: skip

    def kill(self, name: str) -> None:
        p = self.procs.get(name)
        if p is not None and p.poll() is None:
            p.kill()
            p.wait()

    def stop_all(self) -> None:
        """Every process this supervisor started is gone when this returns."""
        for p in self.procs.values():
            if p.poll() is None:
                p.terminate()
        end = time.time() + 3.0
        for p in self.procs.values():
            try:
                p.wait(max(0.01, end - time.time()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for log in self._logs:
            log.close()

    def alive(self) -> list[str]:
        return [n for n, p in self.procs.items() if p.poll() is None]

    # ---- the run -------------------------------------------------------------------------------------------------
    def run(self) -> dict:
        """Start, run for ``spec.duration`` s, stop; returns what happened (events, exits, wall times)."""
        spec = self.spec
        self.out.mkdir(parents=True, exist_ok=True)
        router = open_session(self.extra_connect, [self.listen], mode="router")
        spec.write(self.out / "runtime.json")  # once the router listens: a node started from it can connect
        bus = Node("supervisor", spec.connect, clock_offset=spec.clock_offsets.get("supervisor", 0.0), seed=spec.seed)
        beats = bus.publisher(m.HEARTBEAT)
        stop = bus.publisher(m.ESTOP)
        hb = bus.subscribe(m.HEARTBEAT, radio_for(spec, self.robot, "supervisor"))
        heard: dict[str, float] = {}
        info: dict = {"endpoint": self.listen, "interrupted": False}
        prev = signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))
        # Ctrl-C stops the run even when this process inherited SIGINT ignored (a background job of a shell)
        prev_int = signal.signal(signal.SIGINT, signal.default_int_handler)
        try:
            t0 = time.time()
            for name, role in self.nodes().items():
                self.spawn(name, role)
            expected = set(self.nodes())
            if self.plant != "sim":  # the end caps come from elsewhere (a robot, another machine)
                expected |= {n for n, idx in end_cap_motors(self.robot).items()}
            bar = tqdm(total=len(expected), desc="starting nodes", unit="node", disable=not self.progress)
            while not expected <= set(heard):
                for r in hb.take():
                    name = m.decode(r.data, m.HEARTBEAT_TYPE).node
                    if name not in heard and name in expected:
                        bar.update(1)
                    heard[name] = time.time()
                dead = [n for n, p in self.procs.items() if p.poll() is not None]
                if dead:
                    raise UserError(f"node(s) {', '.join(dead)} exited while starting (see {self.out / 'logs'})")
                if time.time() - t0 > START_TIMEOUT:
                    missing = sorted(expected - set(heard))
                    raise UserError(f"node(s) {', '.join(missing)} did not start within {START_TIMEOUT:.0f} s")
                beats.put(m.heartbeat(bus.now(), "supervisor", m.READY, 0.0))
                time.sleep(0.1)
            bar.close()
            info["start_s"] = time.time() - t0
            info.update(self._clock(bus, beats, stop))
        except KeyboardInterrupt:
            info["interrupted"] = True
        finally:
            signal.signal(signal.SIGTERM, prev)
            signal.signal(signal.SIGINT, prev_int)
            end = time.time() + STOP_TIMEOUT
            while self.alive() and time.time() < end:
                beats.put(m.heartbeat(bus.now(), "supervisor", m.STOPPING, 0.0))
                time.sleep(0.1)
            info["left_running"] = self.alive()
            self.stop_all()
            for name, p in self.procs.items():
                self.exits.setdefault(name, []).append(p.returncode)
            bus.close()
            router.close()
        info["events"], info["exits"], info["crashed"] = self.events, self.exits, self.crashed
        return info

    def _clock(self, bus: Node, beats, stop) -> dict:
        spec = self.spec
        faults = sorted(spec.faults, key=lambda f: f.at)
        estop, release_until = False, -1.0
        start = bus.now()
        bar = tqdm(total=round(spec.duration), desc="running", unit="s", disable=not self.progress)
        shown = 0
        while True:
            t = bus.now() - start
            if t >= spec.duration:
                break
            while faults and faults[0].at <= t:
                f = faults.pop(0)
                self.events.append({"run_time": round(t, 3), "event": f.kind, "node": f.node})
                if f.kind == "kill":
                    self.kill(f.node)
                    self.exits.setdefault(f.node, []).append(self.procs[f.node].returncode)
                elif f.kind == "restart":
                    self.kill(f.node)
                    self.spawn(f.node, self.roles[f.node])
                elif f.kind in ("estop", "release"):
                    estop = f.kind == "estop"
                    release_until = -1.0 if estop else t + 1.0
            beats.put(m.heartbeat(bus.now(), "supervisor", m.RUNNING, t))
            if estop or t < release_until:  # repeated (a release for 1 s), so that a lossy link still carries it
                stop.put(m.boolean(estop))
            for name, p in self.procs.items():  # a node that died on its own: said once, the run goes on
                if p.poll() is not None and name not in self.crashed and not any(
                        e["node"] == name and e["event"] in ("kill", "restart") for e in self.events):  # fmt: skip
                    self.crashed[name] = p.returncode
                    self.events.append({"run_time": round(t, 3), "event": f"exited ({p.returncode})", "node": name})
            if "plant" in self.procs and self.procs["plant"].poll() is not None:
                raise UserError(f"the plant exited (code {self.procs['plant'].returncode}); see {self.out / 'logs'}")
            if int(t) > shown:
                bar.update(int(t) - shown)
                shown = int(t)
            time.sleep(0.1 - (bus.now() - start - t) % 0.1)
        bar.close()
        return {"run_s": bus.now() - start, "run_start_unix_s": start - spec.clock_offsets.get("supervisor", 0.0)}

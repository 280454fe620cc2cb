"""Probe (issue 32, the low-gravity gap): what makes SUPERball's face tips slower at low gravity in our model,
measured against the closed-form fall of a rigid body about an edge.

For each of the six packaged stepwise configurations and gravity x1, x0.5, x0.25, x0.1, from rest on its ring face
with the configuration held (control at 100 Hz so that times resolve to 10 ms):

- ``t_cross``: when the centre of mass passes over an edge of the bottom triangle (the actuation phase: the motors
  reel in and the shape leans until it balances on the edge);
- ``t_land``: when an end cap off that edge touches the ground (the fall ends);
- the closed form of the fall: the shape frozen at ``t_cross`` as a rigid body (end caps and tubes with their
  masses) pivoting about the edge, I theta'' = M g R sin(theta), from the measured angular speed at the crossing to
  the angle at which its first other end cap meets the ground:
  t = integral_0^alpha dtheta / sqrt(omega0^2 + 2 M g R / I (1 - cos theta)).

    python benchmarks/probes/low_gravity_tip.py
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from scipy.integrate import quad

import superball.control as control
from superball.model import get_robot
from superball.physics.mjcf import Variant, World
from superball.physics.mujoco_sim import Simulator

DATA = Path(control.__file__).parent / "data"
GRAVITIES = (1.0, 0.5, 0.25, 0.1)
HOLD = 20.0  #: s, the longest the configuration is held
#: the model choices varied: contact softness, rolling friction, the rods' angular damping, motor speed
VARIANTS = (
    ("model as it is", {}, None),
    ("contact time constant 0.05 s (softer; default 0.02)", {"contact_timeconst": 0.05}, None),
    ("rolling friction 0 (default 0.04 m)", {"rolling_friction": 0.0}, None),
    ("rod angular damping x10", {"rod_angular_damping": 10 * World().rod_angular_damping}, None),
    ("motor speed x2", {}, Variant(motor_speed=2.0)),
    ("motor speed x0.5", {}, Variant(motor_speed=0.5)),
)


def masses(robot):
    """Point masses at the end caps and the tubes' uniform masses: (n_nodes,) [kg], [(i, j, kg)]."""
    node = np.zeros(robot.n_nodes)
    tubes = []
    for rod in robot.rods:
        i, j = (robot.node_index(n) for n in rod.nodes)
        node[[i, j]] += rod.mass * rod.end_mass_fraction / 2
        tubes.append((i, j, rod.mass * (1 - rod.end_mass_fraction)))
    return node, tubes


def edge_frame(p, a, b):
    """Components of points ``p`` (n, 3) perpendicular to the ground edge a-b: (n, 2) = (across, up) [m], the across
    axis pointing away from the triangle's interior is chosen by the caller's sign."""
    e = (p[b] - p[a]) / np.linalg.norm(p[b] - p[a])
    r = p - p[a]
    r = r - np.outer(r @ e, e)
    across = np.cross(e, [0.0, 0.0, 1.0])
    return np.stack([r @ across, r[:, 2]], axis=1)


def rigid_fall(p, com, node_m, tubes, a, b, sign, omega0, g, cap):
    """The closed-form fall time [s] of the frozen shape about edge a-b, and the angle [rad] it falls through."""
    q = edge_frame(np.vstack([p, com]), a, b) * [sign, 1.0]
    pts, c = q[:-1], q[-1]
    inertia = float(node_m @ (pts**2).sum(axis=1))
    for i, j, m in tubes:  # a uniform rod: m/3 (|a|^2 + a.b + |b|^2) about the axis
        inertia += m / 3 * (pts[i] @ pts[i] + pts[i] @ pts[j] + pts[j] @ pts[j])
    mass = node_m.sum() + sum(m for *_, m in tubes)
    radius = float(np.hypot(*c))
    # rotating by theta about the edge towards +across lowers a point at (x, z) to height z cos - x sin; an end cap
    # off the edge lands when its centre comes down to the cap radius
    alphas = []
    for k, (x, z) in enumerate(pts):
        if k in (a, b) or x <= 0.01:
            continue
        rr, phi = math.hypot(x, z - 0.0), math.atan2(z, x)  # the end cap's angle above the across axis
        target = math.asin(min(1.0, cap / rr))
        alphas.append(phi - target)
    alpha = min(alphas)
    k = 2 * mass * g * radius / inertia
    t, _ = quad(lambda th: 1.0 / math.sqrt(omega0**2 + k * (1 - math.cos(th))), 0.0, alpha)
    return t, alpha


def one(robot, c, g, world=None, variant=None):
    sim = Simulator(robot, None, World(**{"gravity_scale": g, **(world or {})}), variant, control_dt=0.01)
    sim.reset(face=c["face"])
    node_m, tubes = masses(robot)
    cap = float(np.max(robot.cap_radii))
    tri = list(sim.faces[c["face"]].nodes)
    cmd = sim.nominal_rest - np.asarray(c["retraction"], float)
    prev = None
    n = int(HOLD / sim.control_dt)
    for _ in range(n):
        sim.advance(cmd)
        st = sim.state()
        p, com = st.node_pos, st.com
        # the signed distance of the centre of mass beyond each edge of the bottom triangle (> 0: outside)
        best = None
        for a, b, o in ((tri[0], tri[1], tri[2]), (tri[1], tri[2], tri[0]), (tri[2], tri[0], tri[1])):
            fr = edge_frame(np.vstack([p, com]), a, b)
            sign = -1.0 if fr[o, 0] > 0 else 1.0  # +across points away from the interior
            lean = sign * fr[-1, 0]
            if best is None or lean > best[0]:
                best = (lean, a, b, sign, math.atan2(sign * fr[-1, 0], fr[-1, 1]))
        lean, a, b, sign, angle = best
        if prev is not None and lean > 0 >= prev[0]:
            omega0 = (angle - prev[4]) / sim.control_dt
            t_cross = sim.time
            t_closed, alpha = rigid_fall(p, com, node_m, tubes, a, b, sign, max(omega0, 0.0), 9.81 * g, cap)
            # then the fall: until an end cap off the edge touches the ground
            for _ in range(n):
                sim.advance(cmd)
                z = sim.state().node_pos[:, 2]
                if any(z[k] < cap + 0.005 for k in range(robot.n_nodes) if k not in (a, b, tri[0], tri[1], tri[2])):
                    return {"t_cross": t_cross, "t_land": sim.time, "fall": sim.time - t_cross,
                            "closed": t_closed, "alpha_deg": math.degrees(alpha), "omega0": omega0}  # fmt: skip
            return None
        prev = best
    return None


def main() -> None:
    robot = get_robot("superball-v1")
    configs = json.loads((DATA / "stepwise_v1.json").read_text())["configurations"]
    print("gravity | config (face) | lean phase t_cross [s] | fall, MuJoCo [s] | fall, rigid closed form [s] | "
          "angle fallen [deg] | omega at crossing [rad/s]")  # fmt: skip
    rows = {}
    for g in GRAVITIES:
        for c in configs:
            r = one(robot, c, g)
            rows[(g, c["face"])] = r
            if r is None:
                print(f"x{g:g} | {c['face']} | no tip within {HOLD:g} s")
                continue
            print(f"x{g:g} | {c['face']} | {r['t_cross']:.2f} | {r['fall']:.2f} | {r['closed']:.2f} | "
                  f"{r['alpha_deg']:.1f} | {r['omega0']:.3f}", flush=True)  # fmt: skip
    print("\nmedians over the six configurations:")
    for g in GRAVITIES:
        rs = [r for (gg, _), r in rows.items() if gg == g and r]
        if rs:
            med = {k: float(np.median([r[k] for r in rs])) for k in ("t_cross", "fall", "closed")}
            print(f"  gravity x{g:g}: lean {med['t_cross']:.2f} s, fall {med['fall']:.2f} s (closed form "
                  f"{med['closed']:.2f} s), tip {med['t_cross'] + med['fall']:.2f} s; {len(rs)} of 6 tipped")  # fmt: skip
    print("\nwhich model choice moves the tip (median over the six configurations, lean + fall [s]):")
    for label, world, variant in VARIANTS:
        out = []
        for g in (1.0, 0.1):
            rs = [r for c in configs if (r := one(robot, c, g, world, variant))]
            lean, fall = (float(np.median([r[k] for r in rs])) for k in ("t_cross", "fall"))
            out.append(f"x{g:g}: {lean:.2f} + {fall:.2f} = {lean + fall:.2f} s ({len(rs)}/6)")
        print(f"  {label}: " + "; ".join(out), flush=True)


if __name__ == "__main__":
    main()

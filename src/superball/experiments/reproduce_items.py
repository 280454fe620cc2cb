"""The thesis items ``superball reproduce`` runs: for each figure or table, the commands at three budgets and how
their results compare with the thesis's numbers.

An :class:`Item` names its thesis figure or table, the registry commands that reproduce it (:class:`Step`, each
with its options per budget), the figures to show and a ``compare`` function that reads the run folders and
returns :class:`Row` s: the quantity, the thesis's value, ours, the stated tolerance and the verdict. A verdict
is ``reproduced`` when ours is within the tolerance, ``differs`` otherwise (with the reason, and where the
hypothesis is examined). Budgets: ``smoke`` (what the tests run, seconds per item), ``quick`` (the whole set in
about 15 min on 2 cores, sizes reduced where said) and ``full`` (the thesis's sizes).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from superball import thesis
from superball.choices import REPRODUCE_BUDGETS

BUDGETS = REPRODUCE_BUDGETS
REPRODUCED, DIFFERS, NOT_COMPARED = "reproduced", "differs", "not compared"
RESULTS = "docs/results.md"  #: where the differences are discussed (in the repository)


@dataclass(frozen=True)
class Step:
    """One command of an item.

    Attributes:
        name: its sub-folder of the item's folder (``--out``).
        command: the words after ``superball``.
        options: per budget, its options; ``{item}`` is replaced by the item's folder.
    """

    name: str
    command: tuple[str, ...]
    options: Mapping[str, tuple[str, ...]]


@dataclass(frozen=True)
class Row:
    """One compared quantity: text as the report prints it."""

    quantity: str
    thesis: str
    ours: str
    tolerance: str
    verdict: str
    why: str = ""


@dataclass(frozen=True)
class Item:
    """One thesis figure, table or section.

    Attributes:
        key: its ``--only`` name (``fig3.7``).
        thesis: the figure, table or section (``Fig. 3.7``).
        title: what it shows, in a few words.
        steps: the commands, run in order.
        compare: reads the item's folder (step folders inside) and returns its rows.
        figures: figure files, relative to the item's folder.
        sizes: per budget, the size in words (e.g. "200 policies of 60 s; thesis 1000").
        needs: importable modules (an extra) without which the item is skipped, with the extra's name.
        cost: per budget, its wall time relative to the others (the longest start first).
    """

    key: str
    thesis: str
    title: str
    steps: tuple[Step, ...]
    compare: Callable[[Path], list[Row]]
    figures: tuple[str, ...] = ()
    sizes: Mapping[str, str] = field(default_factory=dict)
    needs: tuple[tuple[str, str], ...] = ()
    cost: Mapping[str, float] = field(default_factory=dict)


def read(path: Path) -> dict:
    """A JSON file of a run folder."""
    return json.loads(Path(path).read_text())


def within(ours: float, ref: float, rtol: float) -> str:
    """``reproduced`` when ``ours`` is within ``rtol`` (relative) of ``ref``."""
    return REPRODUCED if abs(ours - ref) <= rtol * abs(ref) else DIFFERS


def verdict(ok: bool) -> str:
    return REPRODUCED if ok else DIFFERS


def wilson(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of a success rate (95 % for z = 1.96)."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, c - h), min(1.0, c + h)


def _o(*words: str) -> dict[str, tuple[str, ...]]:
    return {b: tuple(words) for b in BUDGETS}


# ---- comparisons ---------------------------------------------------------------------------------------------------


def _xval(d: Path) -> list[Row]:
    s = read(d / "xval" / "summary.json")
    e, t = s["errors"], s["targets"]
    p = s["peaks_g"]
    return [
        Row("payload position, E-L vs MuJoCo at impact", "\"close to zero\"", f"{e['position']:.2%} of the diameter",
            f"<= {t['position']:.0%}", verdict(e["position"] <= t["position"])),
        Row("payload velocity, E-L vs MuJoCo", "\"close to zero\"", f"{e['velocity']:.2%} of the impact speed",
            f"<= {t['velocity']:.0%}", verdict(e["velocity"] <= t["velocity"])),
        Row("peak payload acceleration, E-L vs MuJoCo", "differs (NTRT's finite differences)",
            f"{p['lagrange_g']:.2f} vs {p['mujoco_g']:.2f} G ({e['peak_acceleration']:.2%})",
            f"<= {t['peak_acceleration']:.0%}", verdict(e["peak_acceleration"] <= t["peak_acceleration"])),
    ]  # fmt: skip


def _drop(d: Path) -> list[Row]:
    s = read(d / "drop" / "summary.json")
    hit = s.get("payload_contact")
    why = ("a rod reaches the payload (MuJoCo) and the Euler-Lagrange model shows the 1.5 m probe's cables cannot stop "
           f"the payload before it; the deceleration until the first collision is {s['peak_g_before_contact']:.1f} G. "
           f"The thesis's frame, pretensions and payload size are not published; see {RESULTS} (Landing)")  # fmt: skip
    ok = abs(s["peak_g"] - thesis.G_AT_1P5_M_RODS) <= 0.15 * thesis.G_AT_1P5_M_RODS and not hit
    return [Row("peak payload G, 1.5 m rods, 15 m/s, 35 deg X / 45 deg Z", f"{thesis.G_AT_1P5_M_RODS} G, safe",
                f"{s['peak_g']:.1f} G" + (f", payload hit ({hit})" if hit else ", safe"), "+-15 %, no payload contact",
                verdict(ok), "" if ok else why)]  # fmt: skip


def _rods(d: Path) -> list[Row]:
    s = read(d / "rods" / "summary.json")
    res = sorted(s["results"], key=lambda r: r["rod_length"])
    g = [r["peak_g"] for r in res]
    rises = sum(b > a for a, b in zip(g, g[1:]))
    ok = g[-1] < g[0] and rises <= len(g) // 4
    safe = s.get("shortest_safe_rod_m")
    return [Row("peak payload G against rod length", "decreasing with rod length",
                f"{g[0]:.1f} G at {res[0]['rod_length']:g} m -> {g[-1]:.1f} G at {res[-1]['rod_length']:g} m, "
                f"{rises} rise(s) in {len(g) - 1} steps; shortest safe rod {safe if safe is not None else 'none'} m",
                "last < first, rises <= 1/4 of the steps", verdict(ok))]  # fmt: skip


def _orientations(d: Path) -> list[Row]:
    s = read(d / "map" / "summary.json")
    n = s["orientations"]
    best = s["best"]["peak_g"]
    return [Row("landing at 15 m/s, 4 m rods: orientations under 25 G without payload contact",
                "a safe set exists (\"< 25 G\" vs Huygens' 32 G; no fraction given)",
                f"{s['safe_fraction']:.1%} of {n} safe; peak G min {best:.1f}, median "
                f"{s['peak_g_percentiles']['50']:.1f}", "safe fraction > 0", verdict(s["safe_fraction"] > 0))]  # fmt: skip


def _faces(d: Path) -> list[Row]:
    s = read(d / "faces" / "summary.json")
    acc = s["heldout_accuracy"]
    return [Row("k-NN face detection, flat ground, held-out poses", "100 %",
                f"{acc:.1%} of {s['heldout_samples']}", "= 100 %", verdict(acc >= 1.0))]  # fmt: skip


def _stepwise(d: Path) -> list[Row]:
    s = read(d / "stepwise" / "summary.json")
    v, ref = s["speed_m_per_min"], s["thesis_m_per_min"]
    ok = within(v, ref, 0.2)
    return [Row("stepwise controller, v1, flat", f"{ref} m/min (hand-tuned)",
                f"{v:.2f} m/min over {s['duration_s']:g} s, peak {s['peak_tension_N']:.0f} N", "+-20 %", ok,
                "" if ok == REPRODUCED else "our six configurations were found by CMA-ES (tip 2.2-2.7 s), the thesis's by "
                "hand and unpublished; the speed is theirs, not the model's")]  # fmt: skip


def _steer(d: Path) -> list[Row]:
    s = read(d / "steer" / "summary.json")
    lf, rf = s["left"]["left_of_straight_m"], s["right"]["left_of_straight_m"]
    return [Row("squeezing a flank face steers", "wide left/right turns",
                f"end point {lf:+.2f} m (left flank) and {rf:+.2f} m (right flank) left of the straight roll's line",
                "opposite signs", verdict(lf * rf < 0),
                "" if lf * rf < 0 else f"a weak, inconsistent effect in our model; see {RESULTS} (steering)")]  # fmt: skip


def _crater(d: Path) -> list[Row]:
    s = read(d / "crater" / "summary.json")
    g0 = s["gen0"]
    lo, hi = wilson(g0["successes"], g0["episodes"])
    ok = lo <= thesis.CRATER["gen0_success"] <= hi
    why = ("random sine-cluster policies barely move our v2 model (median "
           f"{g0['median_distance_m'] or 0:.1f} m in {s['duration_s']:g} s); on flat ground none of 100 reaches 25 m "
           "either, commanding 0.3-20 Hz at 100 Hz does not help, twice the motors' speed helps most (the "
           "probes in docs/notes/issue-32.md). The thesis gives neither the crater's geometry nor NTRT's v2 mass "
           f"distribution; see {RESULTS} (Locomotion)")  # fmt: skip
    return [Row(f"crater escape ({s['escape_m']:g} m), generation 0 random policies",
                f"{thesis.CRATER['gen0_success']:.0%} (110 of 1000)",
                f"{g0['successes']} of {g0['episodes']} ({g0['success_rate']:.1%}; 95 % interval {lo:.1%}-{hi:.1%})",
                "thesis inside our 95 % interval", verdict(ok), "" if ok else why)]  # fmt: skip


SHIPPED_GAIT = "packaged:gait-coevolved-v2"


def _coevolve(d: Path) -> list[Row]:
    s = read(d / "coevolve" / "summary.json")
    best = s["best_distance_m"]
    ok = best > thesis.COEVOLUTION_M
    rows = [Row("co-evolved step gait, 24 actuators, distance in 60 s", f"> {thesis.COEVOLUTION_M:g} m",
                f"{best:.1f} m after {s['generations_run']} generations ({s['episodes']} episodes)",
                f"> {thesis.COEVOLUTION_M:g} m", verdict(ok),
                "" if ok else "fewer generations than the thesis's run at this budget; `--budget full` runs 100")]  # fmt: skip
    if (d / "shipped" / "summary.json").exists():
        m = read(d / "shipped" / "summary.json")["distance_m"]
        rows.append(Row(f"the shipped co-evolved gait ({SHIPPED_GAIT}, 100 generations), replayed 60 s from its start",
                        f"> {thesis.COEVOLUTION_M:g} m", f"{m:.1f} m", f"> {thesis.COEVOLUTION_M:g} m",
                        verdict(m > thesis.COEVOLUTION_M)))  # fmt: skip
    return rows


LEARNED = {"mdgps_full_6": ("MDGPS full, 6 initial states", "packaged:mdgps-full-v1"),
           "mdgps_limited_6": ("MDGPS limited, 6 initial states", "packaged:mdgps-limited-v1"),
           "mdgps_limited_1": ("MDGPS limited, 1 initial state", "packaged:mdgps-limited-1-v1"),
           "open_loop_mean": ("open-loop mean of the full policy", "packaged:mdgps-full-v1")}  # fmt: skip
#: the safety layer the MDGPS columns run behind: the thesis's check, unsafe commands scaled towards nominal
LEARNED_SAFETY = "ray:packaged:safety-free-v1"
LOW_GRAVITY_WHY = (
    "in our model the face tips slow down at low gravity as a rigid body's fall about an edge does, "
    "which the thesis's numbers do not show (docs/notes/issue-32.md, low gravity)"
)
UPHILL_WHY = ("the thesis gives no slope angle; ours is 5 degrees. Neither the safety layer nor the tilted inputs hold the "
              "policy back, and at the gentler slope where our stepwise controller keeps the thesis's share of its flat "
              "distance the policy keeps the thesis's share too (benchmarks/probes/uphill_mdgps.py, "
              "docs/notes/issue-32.md, uphill)")  # fmt: skip


def _table61(d: Path) -> list[Row]:
    s = read(d / "table61" / "table61.json")
    rows = []
    why = ("our stepwise configurations were found by CMA-ES and roll faster than the thesis's hand-tuned ones on flat "
           "ground; on the other rows the difference is the model's. "
           f"See {RESULTS} (Table 6.1) and, for low gravity, docs/notes/issue-32.md")  # fmt: skip
    for cond, row in s["table"].items():
        cell = row.get("stepwise", {})
        if cell.get("mean_m") is None or cell.get("thesis_m") is None:
            continue
        ok = within(cell["mean_m"], cell["thesis_m"], 0.2)
        rows.append(Row(f"Table 6.1 {cond}, hand-engineered", f"{cell['thesis_m']:.2f} m",
                        f"{cell['mean_m']:.2f} +- {cell['std_m']:.2f} m ({cell['trials']} trials)", "+-20 %", ok,
                        "" if ok == REPRODUCED else why))  # fmt: skip
    if (d / "mdgps" / "table61.json").exists():
        rows += _table61_learned(read(d / "mdgps" / "table61.json"))
    for cond, row in s["table"].items():
        cell = row.get("rl", {})
        if cell.get("mean_m") is None:
            continue
        ref = thesis.TABLE_6_1[cond]["mdgps_full_6"]
        rows.append(Row(f"Table 6.1 {cond}, PPO (ours, packaged:ppo-full-v1, no safety layer)",
                        f"MDGPS full: {ref:.2f} m", f"{cell['mean_m']:.2f} +- {cell['std_m']:.2f} m "
                        f"({cell['trials']} trials)", "-", NOT_COMPARED))  # fmt: skip
    return rows


def _table61_learned(s: dict) -> list[Row]:
    """The learned columns: the shipped MDGPS policies behind the thesis's safety check, against the thesis's."""
    rows = []
    for col, (name, policy) in LEARNED.items():
        for cond, row in s["table"].items():
            cell = row.get(col, {})
            if cell.get("mean_m") is None or cell.get("thesis_m") is None:
                continue
            ok = within(cell["mean_m"], cell["thesis_m"], 0.2)
            why = (UPHILL_WHY if cond == "uphill" else LOW_GRAVITY_WHY if cond in ("gravity 10 %", "gravity 50 %")
                   else f"learned in our model, not NTRT's; see {RESULTS} (Table 6.1)")  # fmt: skip
            rows.append(Row(f"Table 6.1 {cond}, {name} ({policy})", f"{cell['thesis_m']:.2f} m",
                            f"{cell['mean_m']:.2f} +- {cell['std_m']:.2f} m ({cell['trials']} trials)", "+-20 %", ok,
                            "" if ok == REPRODUCED else why))  # fmt: skip
    return rows


def _safety(d: Path) -> list[Row]:
    b = read(d / "bench" / "bench.json")
    us = b["query_us"]
    return [Row("nearest-safe-action lookup, one query", f"~{b['thesis_query_us']:.0f} us (FLANN, ~100 M entries)",
                f"{us:.1f} us median (faiss HNSW, {b['entries']} entries), recall {b['recall_near']:.3f}",
                "<= thesis", verdict(us <= b["thesis_query_us"]))]  # fmt: skip


def _estimation(d: Path) -> list[Row]:
    s = read(d / "study" / "summary.json")
    c = s["calibration"]
    rows = [Row("UWB self-calibration: anchors from the truth after alignment",
                "~20 cm from tape measurements (authors' fit)", f"{c['truth']['anchor_rms_aligned_m'] * 100:.1f} cm RMS",
                "<= 20 cm", verdict(c["truth"]["anchor_rms_aligned_m"] <= 0.2))]  # fmt: skip
    for part, fig in (("local", "Fig. 5.5"), ("global", "Figs 5.6-5.7")):
        r = {k: v["endcap_rmse_m"] for k, v in s[part].items() if isinstance(v, dict) and k != "full, poor start"}
        rows.append(Row(f"UKF {part} tracking ({fig}), end-cap RMSE, full setting", "tracks (plots only)",
                        f"{r['full'] * 100:.1f} cm", "< 10 cm", verdict(r["full"] < 0.1)))  # fmt: skip
        ok = r["four_anchors"] >= r["full"]
        rows.append(Row(f"UKF {part} tracking, 4 of 8 anchors", "slower and noisier than full",
                        f"{r['four_anchors'] * 100:.1f} cm vs {r['full'] * 100:.1f} cm", ">= full", verdict(ok)))  # fmt: skip
        ok = r["constant_offsets"] <= 1.5 * r["full"]
        rows.append(Row(f"UKF {part} tracking, constant offsets", "\"minimal impact\"",
                        f"{r['constant_offsets'] * 100:.1f} cm vs {r['full'] * 100:.1f} cm", "<= 1.5 x full",
                        verdict(ok), "" if ok else "our simulated offsets are per device pair, sums of two antenna "
                        f"delays: one constant offset misses them by centimetres; see {RESULTS} (State estimation)"))  # fmt: skip
    return rows


# ---- the items -----------------------------------------------------------------------------------------------------

ITEMS: tuple[Item, ...] = (
    Item("fig3.4", "Figs 3.4-3.6", "MuJoCo against the Euler-Lagrange model at impact",
         (Step("xval", ("landing", "xval"), _o()),), _xval, ("xval/xval.png",),
         {b: "2 m probe at 11.4 m/s, 50 us steps" for b in BUDGETS}),
    Item("sec3.4", "§3.4", "one drop test, 1.5 m rods at 15 m/s",
         (Step("drop", ("landing", "drop"), _o()),), _drop, ("drop/drop.png",),
         {b: "one drop" for b in BUDGETS}),
    Item("fig3.7", "Fig. 3.7", "peak G and cable force against rod length",
         (Step("rods", ("landing", "rods"), {"smoke": ("--lengths", "1.5,2.5"), "quick": (), "full": ()}),), _rods,
         ("rods/rods.png",), {"smoke": "2 rod lengths", "quick": "1-4 m in 0.25 m steps", "full": "1-4 m in 0.25 m steps"}),
    Item("fig3.8", "Fig. 3.8", "landing-orientation map, 4 m rods",
         (Step("map", ("landing", "orientations"), {"smoke": ("--count", "4"), "quick": ("--count", "400"),
                                                     "full": ("--count", "2000")}),),
         _orientations, ("map/orientation_map.png",),
         {"smoke": "4 orientations", "quick": "400 orientations (thesis: all)", "full": "2000 orientations"},
         cost={"quick": 40}),
    Item("sec6.2", "§6.2", "k-NN face detection from the accelerometers",
         (Step("faces", ("faces", "train"), {"smoke": ("--samples", "3"), "quick": (), "full": ()}),), _faces, (),
         {"smoke": "3 poses per face", "quick": "20 poses per face", "full": "20 poses per face"}),
    Item("fig6.5", "Fig. 6.5, Table 6.1", "the stepwise controller on flat ground",
         (Step("stepwise", ("stepwise",), {"smoke": ("--duration", "8"), "quick": (), "full": ()}),), _stepwise,
         ("stepwise/com_path.png",), {"smoke": "8 s", "quick": "60 s", "full": "60 s"}),
    Item("fig6.4", "Fig. 6.4", "steering by squeezing a flank face",
         (Step("steer", ("steer",), {"smoke": ("--duration", "8"), "quick": (), "full": ()}),),
         _steer, ("steer/steering.png",), {"smoke": "8 s rolls", "quick": "60 s rolls", "full": "60 s rolls"}),
    Item("sec6.3.1", "§6.3.1, Figs 6.7-6.8", "crater escape by random sine policies",
         (Step("crater", ("crater",), {
             "smoke": ("--gen0", "4", "--perturbations", "1", "--compare", "2", "--cma-popsize", "0", "--duration", "4"),
             "quick": ("--gen0", "400", "--compare", "50", "--cma-popsize", "0"),
             "full": ()}),), _crater, ("crater/crater.png",),
         {"smoke": "4 policies of 4 s", "quick": "400 policies of 60 s (thesis 1000), 50 + 50 compared, no CMA-ES",
          "full": "1000 policies of 60 s, generation 1, 100 + 100 compared, CMA-ES"}, cost={"quick": 280}),
    Item("fig6.10", "Fig. 6.10", "cooperative co-evolution of step gaits",
         (Step("coevolve", ("coevolve",), {
             "smoke": ("--generations", "1", "--population", "2", "--replace", "1", "--evaluations", "2",
                       "--duration", "4"),
             "quick": ("--generations", "20"), "full": ()}),
          Step("shipped", ("sim",), {b: ("--robot", "superball-v2", "--controller", f"gait:{SHIPPED_GAIT}",
                                          "--duration", "60") for b in BUDGETS})), _coevolve,
         ("coevolve/learning_curve.png", "shipped/com_path.png"),
         {"smoke": "1 generation of 2", "quick": "20 generations of 50 episodes (thesis 100)",
          "full": "100 generations of 50 episodes"}, cost={"quick": 310}),
    Item("table6.1", "Table 6.1", "distance per 60 s trial across conditions",
         (Step("table61", ("table61",), {
             "smoke": ("--conditions", "normal,rocky", "--controllers", "stepwise", "--trials", "1", "--duration", "5"),
             "quick": ("--controllers", "stepwise,rl", "--policy-rl", "packaged:ppo-full-v1", "--trials", "2"),
             "full": ("--controllers", "stepwise,rolling,rl", "--policy-rl", "packaged:ppo-full-v1")}),
          Step("mdgps", ("table61",), {
              "smoke": ("--conditions", "normal", "--controllers", "mdgps_full_6", "--policy-full", LEARNED["mdgps_full_6"][1],
                        "--safety", LEARNED_SAFETY, "--trials", "1", "--duration", "5"),
              **{b: ("--controllers", ",".join(LEARNED), "--policy-full", LEARNED["mdgps_full_6"][1],
                     "--policy-limited", LEARNED["mdgps_limited_6"][1], "--policy-limited-1",
                     LEARNED["mdgps_limited_1"][1], "--open-loop-policy", LEARNED["open_loop_mean"][1],
                     "--safety", LEARNED_SAFETY, "--trials", t) for b, t in (("quick", "2"), ("full", "5"))}})),
         _table61, ("table61/paths.png", "mdgps/paths.png"),
         {"smoke": "2 conditions, 1 trial of 5 s; MDGPS full 1 trial", "quick": "11 conditions, 2 trials of 60 s "
          "(thesis 5), the shipped MDGPS policies behind the thesis's check", "full": "11 conditions, 5 trials of 60 s"},
         needs=(("torch", "rl"), ("stable_baselines3", "rl")), cost={"quick": 400}),
    Item("sec6.3.3", "§6.3.3", "the nearest-safe-action lookup",
         (Step("db", ("safety", "build"), {"smoke": ("--statics", "free", "--rays", "200", "--chunk", "100"),
                                           "quick": ("--statics", "free", "--rays", "10000"),
                                           "full": ("--statics", "free", "--rays", "100000")}),
          Step("bench", ("safety", "bench"), {b: ("--database", "{item}/db", "--queries", q)
                                              for b, q in (("smoke", "50"), ("quick", "500"), ("full", "1000"))})),
         _safety, (), {"smoke": "~400 safe vectors, the thesis's free-floating check",
                       "quick": "~20 000 safe vectors, free-floating check (thesis ~100 M)",
                       "full": "~200 000 safe vectors, free-floating check"},
         needs=(("faiss", "safety"),), cost={"quick": 70}),
    Item("ch5", "§5.1.3, Figs 5.4-5.7", "UWB self-calibration and UKF tracking in four settings",
         (Step("study", ("estimation-study",), {
             "smoke": ("--calibration-duration", "40", "--local-duration", "8", "--global-duration", "8"),
             "quick": (), "full": ()}),), _estimation,
         ("study/fig5_4_overview.png", "study/fig5_5_local.png", "study/fig5_6_global.png"),
         {"smoke": "40 s calibration, 8 s tracking", "quick": "200 s calibration, 30 s tracking",
          "full": "200 s calibration, 30 s tracking"}, cost={"quick": 90}),
)  # fmt: skip

KEYS = tuple(i.key for i in ITEMS)

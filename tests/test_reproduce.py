"""superball reproduce: items valid at every budget, verdict rules, a resumable run with its report, Ctrl-C, the
browser check, and the packaged policy reaching its recorded result."""

import base64
import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from superball.choices import REPRODUCE_ITEMS
from superball.cli import main
from superball.cli.main import parser
from superball.control.packaged import ARTEFACTS, default_folder, resolve
from superball.errors import UserError
from superball.experiments.report import browser_check, item_verdict
from superball.experiments.reproduce import command_line
from superball.experiments.reproduce_items import BUDGETS, ITEMS, KEYS, Row, wilson, within

ROOT = Path(__file__).resolve().parents[1]


def test_item_keys_are_the_options_choices():
    assert KEYS == REPRODUCE_ITEMS and len(set(KEYS)) == len(KEYS)


@pytest.mark.parametrize("budget", BUDGETS)
def test_every_items_command_line_parses_at_every_budget(budget, tmp_path):
    for item in ITEMS:
        assert item.sizes.get(budget), f"{item.key}: no size stated for {budget}"
        for step in item.steps:
            words = command_line(step, budget, tmp_path / item.key, 1, None)
            args = parser().parse_args(words[1:])  # exits on a misspelt option
            assert args.entry.command == step.command
            if "--out" in words:
                assert words[words.index("--out") + 1] == str(tmp_path / item.key / step.name)


def test_verdict_rules():
    assert within(10.0, 10.266, 0.2) == "reproduced" and within(13.7, 10.266, 0.2) == "differs"
    lo, hi = wilson(0, 200)
    assert lo == 0.0 and 0.018 < hi < 0.020  # the rule of three's neighbour: 0 of 200 excludes 11 %
    lo, hi = wilson(110, 1000)
    assert lo < 0.11 < hi and hi - lo < 0.04
    rows = [Row("a", "1", "1", "x", "reproduced"), Row("b", "1", "2", "x", "differs")]
    assert item_verdict({"status": "done"}, rows) == "partly (1 of 2)"
    assert item_verdict({"status": "done"}, rows[:1]) == "reproduced"
    assert item_verdict({"status": "skipped", "error": "needs superball[rl]"}, []) == "skipped (needs superball[rl])"
    assert item_verdict({}, []) == "not run yet"


def test_table61_compares_every_learned_cell_the_thesis_has_and_says_why_one_differs(tmp_path):
    from superball.experiments.reproduce_items import ITEMS
    from superball.thesis import TABLE_6_1

    def cell(m):
        return {"mean_m": m, "std_m": 0.5, "trials": 2}

    table = {c: {"stepwise": {**cell(10.0), "thesis_m": TABLE_6_1[c]["stepwise"]},
                 "mdgps_full_6": {**cell(TABLE_6_1[c]["mdgps_full_6"] * 1.1), "thesis_m": TABLE_6_1[c]["mdgps_full_6"]},
                 "mdgps_limited_1": {**cell(1.0), "thesis_m": TABLE_6_1[c]["mdgps_limited_1"]}}
             for c in ("normal", "uphill", "input noise 0 %")}  # fmt: skip
    for step in ("table61", "mdgps"):
        (tmp_path / step).mkdir()
        (tmp_path / step / "table61.json").write_text(json.dumps({"table": table}))
    (item,) = [i for i in ITEMS if i.key == "table6.1"]
    rows = {r.quantity: r for r in item.compare(tmp_path)}
    full = [r for q, r in rows.items() if "MDGPS full" in q]
    assert len(full) == 3 and all(r.verdict == "reproduced" and not r.why for r in full)  # 10 % off: within 20 %
    one = [r for q, r in rows.items() if "1 initial state" in q]
    assert len(one) == 2 and all(r.verdict == "differs" and r.why for r in one)  # no thesis cell at 0 % noise: none
    assert "slope" in rows["Table 6.1 uphill, MDGPS limited, 1 initial state (packaged:mdgps-limited-1-v1)"].why


def test_a_bad_only_names_what_is_allowed(tmp_path, capsys):
    assert main(["reproduce", "--only", "fig9.9", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "fig9.9" in err and "fig3.7" in err and "table6.1" in err


def test_smoke_run_writes_a_self_contained_report_and_resumes(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["reproduce", "--budget", "smoke", "--only", "sec3.4,fig3.7", "--out", str(out), "--quiet"]) == 0
    state = json.loads((out / "reproduce.json").read_text())
    assert set(state["items"]) == {"sec3.4", "fig3.7"} and state["budget"] == "smoke"
    drop = state["items"]["sec3.4"]
    assert drop["status"] == "done" and drop["rows"][0]["thesis"].startswith("21.4 G")
    assert drop["rows"][0]["verdict"] == "differs" and "payload" in drop["rows"][0]["why"]  # the 1.5 m probe's hit
    page = (out / "report.html").read_text()
    assert page.count("src='data:image/png;base64,") == 2  # drop.png and rods.png, embedded
    assert "http://" not in page and "https://" not in page  # nothing fetched
    md = (out / "report.md").read_text()
    assert "superball reproduce --budget smoke --only sec3.4" in md and "superball landing drop" in md
    log = out / "items" / "sec3.4" / "drop.log"
    before = log.stat().st_mtime_ns
    capsys.readouterr()
    assert main(["reproduce", "--budget", "smoke", "--only", "sec3.4,fig3.7", "--out", str(out)]) == 0
    assert "2 item(s) already done" in capsys.readouterr().out
    assert log.stat().st_mtime_ns == before  # not run again
    assert json.loads((out / "reproduce.json").read_text())["wall_s"] >= state["wall_s"] > 0  # wall time adds up
    assert main(["reproduce", "--budget", "quick", "--only", "sec3.4", "--out", str(out)]) == 2
    assert "another budget" in capsys.readouterr().err


def ctrl_c_able() -> None:
    """In the child before it starts: SIGINT at its default, as in a terminal's foreground job. A test run started
    in the background of a shell without job control inherits SIGINT ignored, and Python then keeps ignoring it."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def running_command(out, timeout: float = 120.0) -> list[str]:
    """Wait until a command of the reproduce run writing into ``out`` is running; its process ids (the test fails when
    none starts, so that a stop is never tested on a run that has already ended)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        pids = subprocess.run(
            ["pgrep", "-f", "--", f"--out {out}/items"], capture_output=True, text=True
        ).stdout.split()
        if pids:
            return pids
        time.sleep(0.05)
    raise AssertionError(f"no command of the reproduce run into {out} started within {timeout:g} s")


def test_ctrl_c_stops_the_running_commands_and_a_rerun_finishes(tmp_path):
    out = tmp_path / "r"
    cmd = [sys.executable, "-m", "superball.cli", "reproduce", "--budget", "smoke", "--only", "fig6.4,sec3.4",
           "--workers", "1", "--out", str(out), "--quiet"]  # fmt: skip
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, preexec_fn=ctrl_c_able)
    running_command(out)  # the steer command has started (it then imports for seconds before it steps)
    p.send_signal(signal.SIGINT)
    text, _ = p.communicate(timeout=120)
    assert p.returncode == 130, text
    assert "rerun the same command to resume" in text
    state = json.loads((out / "reproduce.json").read_text())
    assert "fig6.4" not in state["items"]  # not recorded as done, nor as failed
    assert "not run yet" in (out / "report.md").read_text()
    left = subprocess.run(["pgrep", "-f", "--", f"--out {out}/items"], capture_output=True, text=True).stdout.split()
    assert not left, f"processes left behind: {left}"
    assert main(["reproduce", "--budget", "smoke", "--only", "fig6.4,sec3.4", "--out", str(out), "--quiet"]) == 0
    assert json.loads((out / "reproduce.json").read_text())["items"]["fig6.4"]["status"] == "done"


def test_a_killed_reproduce_takes_its_commands_with_it_and_a_damaged_record_is_refused(tmp_path, capsys):
    out = tmp_path / "r"
    cmd = [sys.executable, "-m", "superball.cli", "reproduce", "--budget", "smoke", "--only", "fig6.4", "--out",
           str(out), "--quiet"]  # fmt: skip
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    running_command(out)
    p.kill()
    p.wait(timeout=30)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        left = subprocess.run(
            ["pgrep", "-f", "--", f"--out {out}/items"], capture_output=True, text=True
        ).stdout.split()
        if not left:
            break
        time.sleep(0.2)
    assert not left, f"commands left running after the kill: {left}"
    (out / "reproduce.json").write_text("{damaged")
    assert main(["reproduce", "--budget", "smoke", "--only", "fig6.4", "--out", str(out)]) == 2
    assert "reproduce.json: not a reproduce record" in capsys.readouterr().err


@pytest.mark.skipif(shutil.which("chromium") is None, reason="needs Debian's chromium (.ci/run installs it)")
def test_browser_check_finds_a_broken_image_and_an_overflow(tmp_path):
    good = tmp_path / "good.html"
    png = (ROOT / "docs" / "notes" / "issue-31-runtime.png").read_bytes()

    img = f"<img style='max-width:100%' src='data:image/png;base64,{base64.b64encode(png).decode()}'>"
    good.write_text(f"<!DOCTYPE html><html><body><p>ok</p>{img}</body></html>")
    res = browser_check(good, tmp_path / "good.png")
    assert res["ok"] and res["images"] == res["images_loaded"] == 1 and (tmp_path / "good.png").stat().st_size > 1000
    bad = tmp_path / "bad.html"
    bad.write_text("<!DOCTYPE html><html><body><img src='missing.png'><table><tr><td><pre style='width:3000px'>"
                   "wide</pre></td></tr></table></body></html>")  # fmt: skip
    res = browser_check(bad, tmp_path / "bad.png")
    assert not res["ok"] and res["images"] == 1 and res["images_loaded"] == 0
    assert any(o.startswith("pre") for o in res["overflowing"])


def test_packaged_names_resolve_and_an_unknown_one_is_refused():
    path = resolve("packaged:ppo-full-v1")
    assert path.exists() and path.with_suffix(".json").exists()
    assert resolve("runs/x/policy.zip") == Path("runs/x/policy.zip")
    assert default_folder("packaged:ppo-full-v1") == Path("runs/ppo-full-v1")
    with pytest.raises(UserError, match="allowed: packaged:ppo-full-v1"):
        resolve("packaged:nope")


@pytest.mark.parametrize("name", sorted(n for n, a in ARTEFACTS.items() if a.command))
def test_each_packaged_policy_still_reaches_its_recorded_result(name, tmp_path):
    a = ARTEFACTS[name]
    for module in a.needs:
        pytest.importorskip(module)
    words = a.command.format(path=f"packaged:{name}").split() + ["--out", str(tmp_path)]
    assert main(words) == 0
    assert a.recorded is not None
    key, recorded = a.recorded
    got = json.loads((tmp_path / a.output).read_text())[key]
    assert abs(got - recorded) <= a.tolerance * recorded, f"{name}: {key} {got:.3f}, recorded {recorded}"


@pytest.mark.slow
def test_the_whole_smoke_budget_runs_and_checks_in_the_browser(tmp_path):
    out = tmp_path / "r"
    words = ["reproduce", "--budget", "smoke", "--workers", "2", "--out", str(out), "--quiet"]
    if shutil.which("chromium"):
        words.append("--browser-check")
    assert main(words) == 0
    state = json.loads((out / "reproduce.json").read_text())
    assert {k: v["status"] for k, v in state["items"].items()} == {k: "done" for k in KEYS}
    assert all(v["rows"] for v in state["items"].values())

"""The report of ``superball reproduce``: ``report.md`` and a self-contained ``report.html`` (figures embedded as
data URIs, no script, no font or style fetched), and its check in a headless browser (:func:`browser_check`)."""

from __future__ import annotations

import base64
import html
import json
import shutil
import subprocess
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from superball.errors import UserError
from superball.experiments.reproduce_items import DIFFERS, NOT_COMPARED, REPRODUCED, Item, Row
from superball.io.runfolder import write_text

CHROMIUM = ("chromium", "chromium-browser", "google-chrome")
#: flags of a headless Chromium that fetches nothing by itself (no sandbox: CI runs as root)
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--hide-scrollbars", "--allow-file-access-from-files")  # fmt: skip
WIDTH = 1280  #: browser window width of the check [px]


def item_verdict(rec: dict, rows: Sequence[Row]) -> str:
    """One word or phrase for an item: its status when not done, else reproduced / differs / partly (k of n)."""
    status = rec.get("status", "pending")
    if status != "done":
        return {"skipped": f"skipped ({rec.get('error', '')})", "failed": "failed"}.get(status, "not run yet")
    compared = [r for r in rows if r.verdict != NOT_COMPARED]
    ok = sum(r.verdict == REPRODUCED for r in compared)
    if not compared:
        return NOT_COMPARED
    if ok == len(compared):
        return REPRODUCED
    return DIFFERS if ok == 0 else f"partly ({ok} of {len(compared)})"


def _whys(rows: Sequence[Row]) -> dict[str, list[str]]:
    """Each distinct reason once, with the rows it explains."""
    out: dict[str, list[str]] = {}
    for r in rows:
        if r.why:
            out.setdefault(r.why, []).append(r.quantity)
    return out


def _rerun(out: Path, budget: str, key: str) -> str:
    return f"superball reproduce --budget {budget} --only {key} --out {out}"


def _figures(out: Path, item: Item) -> list[Path]:
    return [out / "items" / item.key / f for f in item.figures if (out / "items" / item.key / f).exists()]


def markdown(out: Path, state: dict, items: Sequence[Item]) -> str:
    budget = state["budget"]
    recs = state["items"]
    lines = [f"# superball reproduce - budget {budget}", "",
             f"{len(items)} thesis items, {state.get('wall_s', 0) / 60:.1f} min of wall time on {state.get('cores')} "
             f"cores ({state.get('workers')} workers); {time.strftime('%Y-%m-%d %H:%M')}. Tolerances are stated per "
             "row; a verdict compares ours with the thesis's number at this budget's size.", "",
             "| item | thesis | what | size | verdict | wall |", "|---|---|---|---|---|---|"]  # fmt: skip
    for i in items:
        rec = recs.get(i.key, {})
        rows = [Row(**r) for r in rec.get("rows", [])]
        wall = f"{rec['wall_s']:.0f} s" if "wall_s" in rec else "-"
        lines.append(f"| [{i.key}](#{i.key.replace('.', '')}) | {i.thesis} | {i.title} | {i.sizes.get(budget, '')} | "
                     f"{item_verdict(rec, rows)} | {wall} |")  # fmt: skip
    for i in items:
        rec = recs.get(i.key, {})
        lines += ["", f"## {i.key}: {i.thesis} - {i.title}", ""]
        if rec.get("error"):
            lines += [f"**{rec.get('status')}**: {rec['error']}", ""]
        rows = [Row(**r) for r in rec.get("rows", [])]
        if rows:
            lines += ["| quantity | thesis | ours | tolerance | verdict |", "|---|---|---|---|---|"]
            lines += [f"| {r.quantity} | {r.thesis} | {r.ours} | {r.tolerance} | {r.verdict} |" for r in rows]
            lines += [
                f"- *why {', '.join(qs)} {'differ' if len(qs) > 1 else 'differs'}*: {why}"
                for why, qs in _whys(rows).items()
            ]
        lines += ["", f"Rerun this item alone: `{_rerun(out, budget, i.key)}`; its commands:", ""]
        lines += [f"    {c}" for c in rec.get("commands", [])] or ["    (not run yet)"]
        for f in _figures(out, i):
            lines += ["", f"![{i.thesis}: {f.name}]({f.relative_to(out)})"]
    return "\n".join(lines) + "\n"


_CSS = """
body { font: 15px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; color: #1b1b1b; margin: 0 auto;
       max-width: 1180px; padding: 24px; }
h1 { font-size: 26px; } h2 { font-size: 20px; margin-top: 36px; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; width: 100%; table-layout: fixed; margin: 10px 0; }
th, td { border: 1px solid #ccc; padding: 4px 7px; text-align: left; vertical-align: top; overflow-wrap: anywhere; }
th { background: #f0f0f0; }
td.reproduced { background: #dff0e0; } td.differs { background: #fbe3d6; } td.other { background: #eee; }
code, pre { font: 13px/1.4 ui-monospace, Menlo, Consolas, monospace; }
pre { background: #f6f6f6; padding: 8px; white-space: pre-wrap; overflow-wrap: anywhere; }
img { max-width: 100%; height: auto; display: block; margin: 12px 0; border: 1px solid #ddd; }
.why { color: #444; }
"""


def _cls(v: str) -> str:
    return (
        "reproduced"
        if v == REPRODUCED
        else "differs"
        if v in (DIFFERS, "failed") or v.startswith("partly")
        else "other"
    )


def page(out: Path, state: dict, items: Sequence[Item]) -> str:
    budget, recs = state["budget"], state["items"]
    e = html.escape
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>superball reproduce ({e(budget)})"
             f"</title><style>{_CSS}</style></head><body>", f"<h1>superball reproduce &mdash; budget {e(budget)}</h1>",
             f"<p>{len(items)} thesis items, {state.get('wall_s', 0) / 60:.1f} min of wall time on "
             f"{state.get('cores')} cores ({state.get('workers')} workers); {time.strftime('%Y-%m-%d %H:%M')}. "
             "Tolerances are stated per row; a verdict compares ours with the thesis's number at this budget's size."
             "</p>", "<table><colgroup><col style='width:9%'><col style='width:15%'><col style='width:30%'>"
             "<col style='width:24%'><col style='width:14%'><col style='width:8%'></colgroup>"
             "<tr><th>item</th><th>thesis</th><th>what</th><th>size</th><th>verdict</th><th>wall</th></tr>"]  # fmt: skip
    for i in items:
        rec = recs.get(i.key, {})
        v = item_verdict(rec, [Row(**r) for r in rec.get("rows", [])])
        wall = f"{rec['wall_s']:.0f} s" if "wall_s" in rec else "-"
        parts.append(f"<tr><td><a href='#{e(i.key)}'>{e(i.key)}</a></td><td>{e(i.thesis)}</td><td>{e(i.title)}</td>"
                     f"<td>{e(i.sizes.get(budget, ''))}</td><td class='{_cls(v)}'>{e(v)}</td><td>{wall}</td></tr>")  # fmt: skip
    parts.append("</table>")
    for i in items:
        rec = recs.get(i.key, {})
        parts.append(f"<h2 id='{e(i.key)}'>{e(i.key)}: {e(i.thesis)} &mdash; {e(i.title)}</h2>")
        if rec.get("error"):
            parts.append(f"<p><b>{e(rec.get('status', ''))}</b>: {e(rec['error'])}</p>")
        rows = [Row(**r) for r in rec.get("rows", [])]
        if rows:
            parts.append("<table><colgroup><col style='width:24%'><col style='width:20%'><col style='width:32%'>"
                         "<col style='width:12%'><col style='width:12%'></colgroup><tr><th>quantity</th><th>thesis"
                         "</th><th>ours</th><th>tolerance</th><th>verdict</th></tr>")  # fmt: skip
            for r in rows:
                parts.append(f"<tr><td>{e(r.quantity)}</td><td>{e(r.thesis)}</td><td>{e(r.ours)}</td>"
                             f"<td>{e(r.tolerance)}</td><td class='{_cls(r.verdict)}'>{e(r.verdict)}</td></tr>")  # fmt: skip
            parts.append("</table>")
            parts += [
                f"<p class='why'><b>Why {e(', '.join(qs))} {'differ' if len(qs) > 1 else 'differs'}:</b> {e(why)}</p>"
                for why, qs in _whys(rows).items()
            ]
        cmds = "\n".join(rec.get("commands", [])) or "(not run yet)"
        parts.append(f"<p>Rerun this item alone: <code>{e(_rerun(out, budget, i.key))}</code>; its commands:</p>"
                     f"<pre>{e(cmds)}</pre>")  # fmt: skip
        for f in _figures(out, i):
            data = base64.b64encode(f.read_bytes()).decode()
            parts.append(f"<img alt='{e(i.thesis)}: {e(f.name)}' src='data:image/png;base64,{data}'>")
    parts.append("</body></html>")
    return "\n".join(parts)


def write_report(out: Path, state: dict, items: Sequence[Item]) -> None:
    """Write ``out/report.md`` and ``out/report.html`` (each whole or not there)."""
    write_text(out / "report.md", markdown(out, state, items))
    write_text(out / "report.html", page(out, state, items))


_CHECK = """<script>
window.addEventListener('load', () => {
  const W = document.documentElement.clientWidth;
  const imgs = [...document.images];
  const over = [...document.querySelectorAll('body *')].filter(el => {
    const r = el.getBoundingClientRect();
    return r.width > 0 && (r.right > W + 1 || el.scrollWidth > el.clientWidth + 1 && getComputedStyle(el).overflowX !== 'visible');
  }).map(el => el.tagName.toLowerCase() + (el.id ? '#' + el.id : '') + ': ' + (el.textContent || '').slice(0, 60));
  const pre = document.createElement('pre'); pre.id = 'superball-check';
  pre.textContent = JSON.stringify({images: imgs.length, images_loaded: imgs.filter(i => i.complete && i.naturalWidth > 0).length,
    page_width: document.documentElement.scrollWidth, window_width: W, height: document.documentElement.scrollHeight,
    overflowing: over});
  document.body.appendChild(pre);
});
</script>"""


def _chromium() -> str:
    for name in CHROMIUM:
        path = shutil.which(name)
        if path:
            return path
    raise UserError("--browser-check: no Chromium found (looked for " + ", ".join(CHROMIUM) + "); install Debian's "
                    "'chromium' package (apt-get install chromium)")  # fmt: skip


def browser_check(report: Path, screenshot: Path, timeout: float = 120.0) -> dict:
    """Open ``report`` in headless Chromium ``WIDTH`` px wide: count the images that loaded, list the elements that
    stick out of the window or scroll sideways, and save a full-page screenshot (at most 16 000 px tall).

    Returns:
        ``images``, ``images_loaded``, ``overflowing`` (element descriptions), ``page_width``, ``window_width``,
        ``height`` [px], ``ok`` (every image loaded, nothing overflowing).
    """
    exe = _chromium()
    with tempfile.TemporaryDirectory() as tmp:
        probe = Path(tmp) / "check.html"
        probe.write_text(report.read_text().replace("</body>", _CHECK + "</body>"))
        flags = [*CHROMIUM_FLAGS, f"--user-data-dir={tmp}/profile", f"--window-size={WIDTH},900"]
        try:
            dom = subprocess.run([exe, *flags, "--virtual-time-budget=10000", "--dump-dom", probe.as_uri()],
                                 capture_output=True, text=True, timeout=timeout, check=True).stdout  # fmt: skip
        except (subprocess.CalledProcessError, subprocess.TimeoutExpired) as err:
            raise UserError(f"--browser-check: {exe} failed on {report}: {err}") from None
        start = dom.find('<pre id="superball-check">')
        if start < 0:
            raise UserError(f"--browser-check: {exe} did not run the page's check on {report} (no result in its DOM)")
        res = json.loads(html.unescape(dom[start + len('<pre id="superball-check">') : dom.index("</pre>", start)]))
        height = min(int(res["height"]) + 40, 16000)
        tmp_png = Path(tmp) / "shot.png"
        subprocess.run([exe, *flags[:-1], f"--window-size={WIDTH},{height}", f"--screenshot={tmp_png}",
                        report.resolve().as_uri()], capture_output=True, timeout=timeout, check=False)  # fmt: skip
        if tmp_png.exists():
            screenshot.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(tmp_png, screenshot)
    res["screenshot"] = str(screenshot) if screenshot.exists() else None
    res["ok"] = res["images"] == res["images_loaded"] and not res["overflowing"] and res["screenshot"] is not None
    return res

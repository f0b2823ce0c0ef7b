"""results.json, report.md and report.html of a ``reproduce`` run, each written atomically.

report.html is one self-contained page: inline CSS, no script, every figure and animation
embedded as a base64 data URI, so it opens offline and can be mailed as one file. report.md
links the same figures by their paths under DIR/figures.
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
from pathlib import Path
from typing import Any

MIME = {".png": "image/png", ".gif": "image/gif", ".mp4": "video/mp4", ".svg": "image/svg+xml"}
VERDICT_COLOURS = {"reproduced": "#1a7f37", "differs": "#9a6700", "not reproduced": "#cf222e"}


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def _finite(obj: Any) -> Any:
    """Non-finite floats → None (strict JSON); numpy scalars → Python."""
    if isinstance(obj, dict):
        return {str(k): _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if hasattr(obj, "item") and not isinstance(obj, (str, bytes)):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_json(results: dict[str, Any], out: Path) -> Path:
    path = out / "results.json"
    _atomic_write(path, json.dumps(_finite(results), indent=1, allow_nan=False) + "\n")
    return path


def summary_rows(results: dict[str, Any]) -> list[tuple[str, str, str, str, str]]:
    """(claim, paper § / figure, paper, ours, verdict) per claim: the report's summary table."""
    return [(c["id"], f"{c['section']} / {c['figure']}", c["paper"], c["ours"], c["verdict"]) for c in results["claims"]]


def _md_cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def summary_markdown(results: dict[str, Any]) -> str:
    """The summary table in Markdown (also what the README quotes)."""
    lines = ["| claim | § / fig. | paper | ours | verdict |", "|---|---|---|---|---|"]
    for row in summary_rows(results):
        lines.append("| " + " | ".join(_md_cell(x) for x in row[:4]) + f" | **{row[4]}** |")
    return "\n".join(lines)


def _header(results: dict[str, Any]) -> list[str]:
    s = results["summary"]
    load = ", ".join(f"{x:.1f}" for x in results["machine"]["load_average_at_end"])
    return [
        f"mode **{results['mode']}**, {len(results['claims'])} claims: "
        + ", ".join(f"{n} {v}" for v, n in s.items())
        + f"; wall time {results['wall_time_s']:.1f} s with {results['jobs']} worker process(es) on {results['machine']['cpus']} CPUs "
        f"(load average at the end {load}); started {results['started_utc']}"
        + ("" if results["completed"] else "; **interrupted: some claims did not run**"),
    ]


def _under(p: Path, out: Path) -> bool:
    try:
        p.resolve().relative_to(out.resolve())
        return True
    except ValueError:
        return False


def _rel(where: str, out: Path) -> str | None:
    """``where`` relative to ``out`` if it is an existing file under it, else None."""
    p = Path(where)
    if p.exists() and _under(p, out):
        return str(p.resolve().relative_to(out.resolve()))
    return None


def animation_rows(results: dict[str, Any], out: Path) -> list[tuple[str, str | None, str]]:
    """(label, relative path or None, the text to show) of every animation of the run."""
    rows = []
    for name, formats in results.get("animations", {}).items():
        for fmt, where in formats.items():
            rel = _rel(where, out)
            rows.append((f"{name}: {fmt}", rel, rel if rel is not None else where))
    return rows


def sweep_table(rows: list[dict[str, Any]]) -> list[list[str]]:
    """The gripper's k_torsion sweep as table rows (header first): per k, A and F arc radius,
    swept angle, travel and straightness; B's travel (the stroke)."""
    table = [["k_torsion (N·m/rad)", "A: r (mm)", "A: arc (°)", "A: travel (mm)", "A: off line", "F: r (mm)", "F: arc (°)", "F: travel (mm)", "F: off line", "B: travel (mm)"]]
    for row in rows:
        cells = [f"{row['k_torsion']:g}"]
        for key in ("A", "F"):
            p = row[key]
            cells += [f"{1e3 * p['radius_m']:.0f}", f"{p['angle_deg']:.0f}", f"{1e3 * p['extent_m']:.1f}", f"{100 * p['straightness']:.1f} %"]
        cells.append(f"{1e3 * row['B']['extent_m']:.1f}")
        table.append(cells)
    return table


def _md_table(table: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(table[0]) + " |", "|" + "---|" * len(table[0])] + ["| " + " | ".join(r) + " |" for r in table[1:]]


def _html_table(table: list[list[str]]) -> str:
    e = html.escape
    head = "".join(f"<th>{e(c)}</th>" for c in table[0])
    body = "".join("<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in table[1:])
    return f"<table><tr>{head}</tr>{body}</table>"


def write_markdown(results: dict[str, Any], out: Path) -> Path:
    lines = ["# trussbot reproduce: the paper's claims against the model", "", *_header(results), "", summary_markdown(results), ""]
    anims = animation_rows(results, out)
    if anims:
        lines += ["## Animations", ""]
        for label, rel, text in anims:
            lines.append(f"- {label}: " + (f"![{label}]({rel})" if rel and rel.endswith(".gif") else (f"[{rel}]({rel})" if rel else text)))
        lines.append("")
    for c in results["claims"]:
        lines += [
            f"## {c['id']}: {c['title']}",
            "",
            f"- paper (Section {c['section']}, {c['figure']}): {c['paper']}",
            f"- ours: {c['ours']}",
            f"- verdict: **{c['verdict']}** — criterion: {c['criterion']}" + (f" ({c['note']})" if c["note"] else ""),
            f"- command: `{c['command']}`",
            f"- wall time: {c['wall_time_s']:.1f} s (computations: {', '.join(c['computations'])}; shared by the claims that read them)",
            "",
        ]
        if isinstance(c["numbers"].get("rows"), list):
            lines += [*_md_table(sweep_table(c["numbers"]["rows"])), ""]
        for f in c["figures"]:
            if f["path"].endswith(".mp4"):
                lines.append(f"[{f['caption']}]({f['path']})")
            else:
                lines.append(f"![{f['caption']}]({f['path']})")
            lines.append("")
    path = out / "report.md"
    _atomic_write(path, "\n".join(lines) + "\n")
    return path


def data_uri(path: Path) -> str:
    mime = MIME.get(path.suffix.lower(), "application/octet-stream")
    return f"data:{mime};base64," + base64.b64encode(path.read_bytes()).decode("ascii")


_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#1f2328;line-height:1.45}
table{border-collapse:collapse;width:100%;font-size:0.9em}th,td{border:1px solid #d0d7de;padding:4px 8px;vertical-align:top;text-align:left}
th{background:#f6f8fa}.verdict{font-weight:bold;white-space:nowrap}code{background:#f6f8fa;padding:1px 4px;border-radius:4px;font-size:0.85em}
figure{display:inline-block;margin:0.5em;vertical-align:top;max-width:100%}figure img,figure video{max-width:100%;border:1px solid #d0d7de}
figcaption{font-size:0.85em;color:#57606a;max-width:560px}section{border-top:1px solid #d0d7de;margin-top:1.5em}
"""


def _media(path: Path, caption: str) -> str:
    cap = html.escape(caption)
    if path.suffix.lower() == ".mp4":
        return f'<figure><video controls loop muted src="{data_uri(path)}"></video><figcaption>{cap}</figcaption></figure>'
    return f'<figure><img alt="{cap}" src="{data_uri(path)}"><figcaption>{cap}</figcaption></figure>'


def write_html(results: dict[str, Any], out: Path) -> Path:
    e = html.escape
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        "<title>trussbot reproduce</title>",
        f"<style>{_CSS}</style></head><body>",
        "<h1>trussbot reproduce: the paper's claims against the model</h1>",
        f"<p>{e(_header(results)[0]).replace('**', '')}</p>",
        "<table><tr><th>claim</th><th>§ / fig.</th><th>paper</th><th>ours</th><th>verdict</th><th>wall (s)</th></tr>",
    ]
    for c in results["claims"]:
        colour = VERDICT_COLOURS.get(c["verdict"], "#1f2328")
        parts.append(
            f"<tr><td><a href='#{e(c['id'])}'>{e(c['id'])}</a></td><td>{e(c['section'])} / {e(c['figure'])}</td><td>{e(c['paper'])}</td>"
            f"<td>{e(c['ours'])}</td><td class='verdict' style='color:{colour}'>{e(c['verdict'])}</td><td>{c['wall_time_s']:.1f}</td></tr>"
        )
    parts.append("</table>")
    anims = [(label, rel) for label, rel, _ in animation_rows(results, out) if rel is not None]
    skipped = [(label, text) for label, rel, text in animation_rows(results, out) if rel is None]
    if anims or skipped:
        parts.append("<section><h2>Animations</h2>")
        parts += [_media(out / rel, label) for label, rel in anims]
        parts += [f"<p>{e(label)}: {e(text)}</p>" for label, text in skipped]
        parts.append("</section>")
    for c in results["claims"]:
        colour = VERDICT_COLOURS.get(c["verdict"], "#1f2328")
        parts += [
            f"<section id='{e(c['id'])}'><h2>{e(c['id'])}: {e(c['title'])}</h2><ul>",
            f"<li>paper (Section {e(c['section'])}, {e(c['figure'])}): {e(c['paper'])}</li>",
            f"<li>ours: {e(c['ours'])}</li>",
            f"<li>verdict: <span class='verdict' style='color:{colour}'>{e(c['verdict'])}</span> — criterion: {e(c['criterion'])}"
            + (f" ({e(c['note'])})" if c["note"] else "") + "</li>",
            f"<li>command: <code>{e(c['command'])}</code></li>",
            f"<li>wall time: {c['wall_time_s']:.1f} s</li></ul>",
        ]
        if isinstance(c["numbers"].get("rows"), list):
            parts.append(_html_table(sweep_table(c["numbers"]["rows"])))
        parts += [_media(out / f["path"], f["caption"]) for f in c["figures"]]
        parts.append("</section>")
    parts.append("</body></html>")
    path = out / "report.html"
    _atomic_write(path, "\n".join(parts) + "\n")
    return path


def write_all(results: dict[str, Any], out: Path) -> list[Path]:
    return [write_json(results, out), write_markdown(results, out), write_html(results, out)]

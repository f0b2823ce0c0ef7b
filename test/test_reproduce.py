"""``trussbot reproduce``: every claim gets a verdict, the reports are written and the HTML page
is self-contained (every image a data URI) and renders in headless Chromium with no broken
image. The run here is ``--quick`` on the analysis claims (one ~10 s computation); the full run
is measured, not tested (README, docs/reproduce.md)."""

from __future__ import annotations

import base64
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from trussbot_core.animate import AnimationUnavailable, ffmpeg_available, write_animation
from trussbot_core.config import load_scenario
from trussbot_core.reproduce import runner, writers
from trussbot_core.reproduce.claims import CLAIMS, VERDICTS, claim_ids

BIN = Path(sys.executable).parent
SUBSET = ("chain-dof", "chain-zero-modes", "ring-locked", "helix-turn")
MAGIC = {"image/png": b"\x89PNG", "image/gif": b"GIF8"}


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("reproduce")
    r = subprocess.run([str(BIN / "trussbot"), "reproduce", "--out", str(out), "--quick", "--only", ",".join(SUBSET), "--jobs", "1", "--no-progress"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    return out


def _sources(page: str) -> list[str]:
    return re.findall(r"<(?:img|video)[^>]*\ssrc=\"([^\"]*)\"", page)


def test_results_json_has_every_selected_claim_with_a_verdict(report: Path) -> None:
    res = json.loads((report / "results.json").read_text())
    assert res["completed"] and res["mode"] == "quick"
    assert [c["id"] for c in res["claims"]] == list(SUBSET)
    for c in res["claims"]:
        assert c["verdict"] in VERDICTS
        assert c["paper"] and c["ours"] and c["criterion"] and c["section"]
        assert c["command"].startswith("trussbot ")
        assert c["wall_time_s"] > 0
    assert res["summary"]["reproduced"] == len(SUBSET)  # the analysis claims hold in the model
    md = (report / "report.md").read_text()
    assert all(f"| {cid} |" in md for cid in SUBSET)


def test_report_html_embeds_every_image(report: Path) -> None:
    page = (report / "report.html").read_text()
    res = json.loads((report / "results.json").read_text())
    figures = {f["path"] for c in res["claims"] for f in c["figures"]}
    assert figures, "the analysis claims carry the mode figures"
    srcs = _sources(page)
    assert len(srcs) >= len(figures)
    for src in srcs:
        mime, data = re.match(r"data:([\w/+.-]+);base64,(.*)", src, re.S).groups()  # type: ignore[union-attr]
        assert base64.b64decode(data).startswith(MAGIC[mime])
    assert not re.search(r"(?:src|href)=\"(?:https?:|file:|//)", page)
    assert "<link" not in page and "<script" not in page


def chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


def test_report_html_renders_in_chromium_without_broken_images(report: Path, tmp_path: Path) -> None:
    exe = chromium()
    if exe is None:
        pytest.skip("headless Chromium not found (install it: bash scripts/install-browser.sh)")
    probe = ("<script>window.addEventListener('load',()=>{const im=[...document.images];"
             "const bad=im.filter(i=>!(i.complete&&i.naturalWidth>0)).length;"
             "document.body.setAttribute('data-probe',im.length+'/'+bad);});</script></body>")
    page = tmp_path / "probe.html"
    page.write_text((report / "report.html").read_text().replace("</body>", probe))
    cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-extensions",
           "--host-resolver-rules=MAP * ~NOTFOUND", f"--user-data-dir={tmp_path / 'chromium'}",
           "--virtual-time-budget=5000", "--dump-dom", page.as_uri()]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    found = re.search(r'data-probe="(\d+)/(\d+)"', r.stdout)
    assert found, f"no probe result (exit {r.returncode}): {r.stderr[-1500:]}"
    total, broken = map(int, found.groups())
    assert total == len(_sources((report / "report.html").read_text())) and total > 0
    assert broken == 0


def test_every_claim_gets_a_verdict_when_computations_fail(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(runner, "run_computation", lambda name, budget, figdir: {"error": f"{name}: failed on purpose", "wall_time_s": 0.0})
    res = runner.run(tmp_path, quick=True, jobs=1, progress=False)
    assert [c["id"] for c in res["claims"]] == claim_ids() and len(claim_ids()) == len(CLAIMS)
    assert all(c["verdict"] == "not reproduced" and "failed on purpose" in c["note"] for c in res["claims"])
    writers.write_all(res, tmp_path)
    assert len(json.loads((tmp_path / "results.json").read_text())["claims"]) == len(CLAIMS)


def test_writers_embed_animations(tmp_path: Path) -> None:
    sc = load_scenario("chain")
    qs = np.stack([sc.q0 + np.array([0.0, 0.0, 0.002 * k]) for k in range(3)])
    figdir = tmp_path / "figures"
    gif = write_animation(qs, sc.truss.edges(), figdir / "a.gif", frames=3, size_px=120)
    assert gif.read_bytes().startswith(b"GIF8")
    res: dict[str, Any] = {
        "mode": "quick", "completed": True, "started_utc": "", "wall_time_s": 1.0, "jobs": 1,
        "machine": {"cpus": 2, "load_average_at_end": [0.0, 0.0, 0.0]}, "summary": {v: 0 for v in VERDICTS},
        "claims": [], "animations": {"chain": {"gif": str(gif), "mp4": "skipped: no ffmpeg"}},
    }
    page = writers.write_html(res, tmp_path).read_text()
    assert "data:image/gif;base64," in page and "skipped: no ffmpeg" in page
    assert "figures/a.gif" in writers.write_markdown(res, tmp_path).read_text()


def test_animation_formats(tmp_path: Path) -> None:
    sc = load_scenario("chain")
    with pytest.raises(ValueError, match="extension"):
        write_animation(sc.q0[None], sc.truss.edges(), tmp_path / "a.avi")
    if not ffmpeg_available():
        with pytest.raises(AnimationUnavailable, match="ffmpeg"):
            write_animation(sc.q0[None], sc.truss.edges(), tmp_path / "a.mp4")
        return
    frames = np.stack([sc.q0, sc.q0 + 0.01])  # two frames, the second shifted 1 cm
    data = Path(write_animation(frames, sc.truss.edges(), tmp_path / "a.mp4")).read_bytes()
    assert data[4:8] == b"ftyp" and len(data) > 1000  # an ISO base-media (MP4) file with content


def test_usage_errors(capsys: pytest.CaptureFixture[str]) -> None:
    from trussbot_core.cli import main

    assert main(["reproduce", "--out", "/tmp/x-never", "--only", "no-such-claim"]) == 2
    assert "no-such-claim" in capsys.readouterr().err
    assert main(["simulate", "gripper", "--out", "/tmp/x-never-sim", "--animate", "x.avi"]) == 2
    assert "--animate" in capsys.readouterr().err


def test_run_time_claims_count_the_chord_moves_where_a_run_takes_them() -> None:
    """A timed run's text gives its Newton iterations per step, and the chord moves before them
    where its configuration takes any (the rings'), so the iteration count is not read alone;
    the paper's budget decides the verdict on the run's own wall time."""
    from trussbot_core.reproduce.claims import _run_time

    ring = {"wall_time_s": 2.0, "steps": 1200, "newton": {"iterations_mean": 5.02, "chord_moves_mean": 2.12, "at_cap": 0}}
    gripper = {"wall_time_s": 0.8, "steps": 2311, "newton": {"iterations_mean": 2.03, "chord_moves_mean": 0.0, "at_cap": 7}}
    slow = {**ring, "wall_time_s": 300.0}
    ring_outcome = _run_time(ring, 1200, 196.7, "")
    assert ring_outcome.ours == "2.0 s for 1200 steps; Newton 5.0 iterations/step after 2.1 chord moves"
    assert ring_outcome.verdict == "reproduced"
    assert _run_time(gripper, 2311, 25.0, "").ours == "0.8 s for 2311 steps; Newton 2.0 iterations/step"
    assert _run_time(slow, 1200, 196.7, "").verdict == "differs"

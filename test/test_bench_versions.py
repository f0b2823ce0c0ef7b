"""bench/bench_versions.py's parts that need no timing: revisions, exports, its table and summary."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parent.parent / "bench"
sys.path.insert(0, str(BENCH))

import bench_versions as bv  # noqa: E402


def _in_git_checkout() -> bool:
    return subprocess.run(["git", "-C", str(bv.REPO), "rev-parse", "HEAD"], capture_output=True).returncode == 0


needs_git = pytest.mark.skipif(not _in_git_checkout(), reason="bench_versions compares git revisions: this tree is not a git checkout")


@needs_git
def test_resolve_gives_the_commit_and_names_what_is_not_one() -> None:
    head = subprocess.run(["git", "-C", str(bv.REPO), "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
    assert bv.resolve("HEAD") == head
    with pytest.raises(ValueError, match="'no-such-revision' is not a commit"):
        bv.resolve("no-such-revision")


@needs_git
def test_export_writes_the_commits_tree(tmp_path: Path) -> None:
    tree = bv.export(bv.resolve("HEAD"), tmp_path / "head")
    committed = subprocess.run(["git", "-C", str(bv.REPO), "show", "HEAD:bench/bench_sim.py"], capture_output=True, text=True, check=True).stdout
    assert (tree / "bench" / "bench_sim.py").read_text(encoding="utf-8") == committed
    assert (tree / "trussbot_core" / "integrator.py").is_file()
    assert not (tmp_path / "head.tar").exists()


def _round(run: str, k: int, old_s: float, new_s: float, same: bool = True) -> bv.Round:
    return bv.Round(run, k, bv.Timing(old_s, 100, "a"), bv.Timing(new_s, 100, "a" if same else "b"))


def test_summary_gives_each_runs_ratio_range_and_state_check() -> None:
    rounds = [_round("gripper", 1, 2.0, 1.5), _round("ring", 1, 8.0, 8.8), _round("gripper", 2, 4.0, 2.0), _round("ring", 2, 10.0, 9.0, same=False)]
    assert [r.ratio for r in rounds] == [0.75, pytest.approx(1.1), 0.5, 0.9]
    assert bv.summary(rounds) == [
        "gripper: new / old 0.50–0.75 over 2 rounds; final states equal to the bit",
        "ring: new / old 0.90–1.10 over 2 rounds; final states differ",
    ]
    assert bv.row(rounds[3]) == "| ring | 2 | 10.00 | 9.00 | 0.90 | 100 / 100 | no |"


def test_json_keeps_every_round_so_far(tmp_path: Path) -> None:
    import json

    path = tmp_path / "rounds.json"
    bv.write_json(path, [_round("gripper", 1, 2.0, 1.0)])
    bv.write_json(path, [_round("gripper", 1, 2.0, 1.0), _round("ring", 1, 4.0, 3.0)])
    saved = json.loads(path.read_text(encoding="utf-8"))
    assert [(r["run"], r["ratio"], r["old"]["wall_s"]) for r in saved] == [("gripper", 0.5, 2.0), ("ring", 0.75, 4.0)]
    assert not path.with_name("rounds.json.tmp").exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["HEAD", "--rounds", "0"], "--rounds must be 1…50, got 0"),
        (["HEAD", "--steps", "-3"], "--steps must be ≥ 1, got -3"),
        (["HEAD", "--runs", "walker"], "invalid choice: 'walker'"),
        ([], "give the baseline revision OLD"),
    ],
)
def test_bad_arguments_are_named(argv: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        bv.main(argv)
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


@needs_git
def test_a_revision_that_is_none_is_named_before_any_work(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        bv.main(["no-such-revision"])
    assert exit_info.value.code == 2
    assert "'no-such-revision' is not a commit" in capsys.readouterr().err


def test_a_version_too_old_to_time_is_named(tmp_path: Path) -> None:
    """A tree whose bench_sim lacks what the worker takes fails with the names it lacks."""
    (tmp_path / "trussbot_core").mkdir()
    (tmp_path / "trussbot_core" / "__init__.py").write_text("", encoding="utf-8")
    (tmp_path / "trussbot_core" / "config.py").write_text("def load_scenario(name):\n    raise AssertionError\n", encoding="utf-8")
    (tmp_path / "trussbot_core" / "integrator.py").write_text("class Simulator:\n    pass\n", encoding="utf-8")
    (tmp_path / "bench").mkdir()
    (tmp_path / "bench" / "bench_sim.py").write_text("PAPER_SECONDS = {}\n\ndef run_gait(sim, steps):\n    pass\n", encoding="utf-8")
    with pytest.raises(RuntimeError, match="the old warm-up worker failed") as failure:
        bv.finish(bv.start_worker(tmp_path, "gripper", 2, None, warm_only=True), "old warm-up")
    assert "has no run_gripper: the revision is older" in str(failure.value)


def test_a_version_from_before_the_newton_step_runs_its_own_configs_one_solve_a_step() -> None:
    from types import SimpleNamespace

    newton = SimpleNamespace(RUN_CONFIGS={"ring": "ring-mm-gravity"}, ITERATIONS=[3, 7, 2])
    linear = SimpleNamespace()  # 62191e2^: neither name
    assert bv.run_config(newton, "ring") == "ring-mm-gravity"
    assert bv.run_config(newton, "gripper") == "gripper"
    assert bv.run_config(linear, "ring") == "ring"
    assert bv.iterations_taken(newton, 3) == 12
    assert bv.iterations_taken(linear, 1200) == 1200


def test_the_1g_ring_runs_the_ring_schedule_on_the_default_ring_in_any_version() -> None:
    from types import SimpleNamespace

    newton = SimpleNamespace(RUN_CONFIGS={"gripper": "gripper", "ring": "ring-mm-gravity"})
    assert bv.run_plan(newton, "ring-1g") == ("ring", "ring")
    assert bv.run_plan(SimpleNamespace(), "ring-1g") == ("ring", "ring")
    assert bv.run_plan(newton, "ring") == ("ring", "ring-mm-gravity")
    assert bv.run_plan(SimpleNamespace(), "gripper") == ("gripper", "gripper")

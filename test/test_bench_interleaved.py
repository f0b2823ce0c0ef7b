"""bench/bench_interleaved.py's parts that need no timing: an old version imported beside the new one."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parent.parent / "bench"
sys.path.insert(0, str(BENCH))

import bench_interleaved as bi  # noqa: E402

import trussbot_core  # noqa: E402


def _in_git_checkout() -> bool:
    return subprocess.run(["git", "-C", str(bi.bench_versions.REPO), "rev-parse", "HEAD"], capture_output=True).returncode == 0


@pytest.mark.skipif(not _in_git_checkout(), reason="bench_interleaved compares git revisions: this tree is not a git checkout")
def test_an_exported_revision_imports_as_a_package_of_its_own(tmp_path: Path) -> None:
    """The export's trussbot_core, under the alias, is a second copy: its own modules and files
    (its relative imports stay inside it) and its own config folder, beside this tree's."""
    tree = bi.bench_versions.export(bi.bench_versions.resolve("HEAD"), tmp_path / "old")
    old = bi.import_alias(tree, "trussbot_core_test_alias")
    integrator = __import__("trussbot_core_test_alias.integrator", fromlist=["Simulator"])
    config = __import__("trussbot_core_test_alias.config", fromlist=["CONFIG_DIR"])
    assert old.__name__ == "trussbot_core_test_alias" and Path(integrator.__file__).resolve().is_relative_to(tree.resolve())
    assert integrator.Simulator is not __import__("trussbot_core.integrator", fromlist=["Simulator"]).Simulator
    assert integrator.compiled.__name__ == "trussbot_core_test_alias.compiled"
    assert (tree / "config").resolve() == config.CONFIG_DIR
    assert Path(trussbot_core.__file__).resolve().parent != Path(old.__file__).resolve().parent
    assert not bi.linear_step_era(old) and not bi.linear_step_era(trussbot_core)  # both have the Newton step's schedules
    with pytest.raises(ValueError, match="has no trussbot_core package"):
        bi.import_alias(tmp_path)


def test_rounds_and_chunks_must_be_positive(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        bi.main(["HEAD", "--rounds", "0"])
    assert "--rounds and --chunk must be at least 1" in capsys.readouterr().err

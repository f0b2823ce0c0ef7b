"""trussbot_ros.node_common and text: typed parameters, bounded text, throttled warnings,
``--help`` of every entry point, start-up errors as one line (params files, ROS arguments,
configuration names) and warnings for unknown parameters."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from trussbot_core.config import config_names
from trussbot_ros.node_common import Param, ParameterError, Throttle, check_params_files
from trussbot_ros.text import short_list, short_name, shorten

REPO = Path(__file__).resolve().parents[1]
ENTRY_POINTS = ("sim_node", "actuation_node", "gait_node", "bag_recorder", "hardware_bridge")


# ------------------------------------------------------------------------------- Param
@pytest.mark.parametrize(("spec", "value", "expected"), [
    (Param("double", 1.0, ""), 2, 2.0), (Param("double", 1.0, ""), 0.5, 0.5), (Param("int", 1, ""), 3, 3),
    (Param("bool", True, ""), False, False), (Param("string", "a", "", choices=("a", "b")), "b", "b"),
    (Param("string[]", None, ""), ["x", "y"], ["x", "y"]), (Param("double[]", None, ""), [1, 0.5], [1.0, 0.5]),
    (Param("double[]", None, ""), None, None)])
def test_param_accepts_and_converts(spec: Param, value, expected) -> None:
    got = spec.check("p", value)
    assert got == expected and type(got) is type(expected)


@pytest.mark.parametrize(("spec", "value", "reason"), [
    (Param("double", 1.0, ""), "fast", "expected a number, got string 'fast'"),
    (Param("double", 1.0, ""), True, "expected a number, got bool True"),
    (Param("double", 1.0, "", minimum=0.0), -1.0, "must be >= 0, got -1"),
    (Param("double", 1.0, "", positive=True), 0.0, "must be > 0"),
    (Param("double", 1.0, ""), math.nan, "must be finite"),
    (Param("int", 1, ""), 2.5, "expected an integer, got double 2.5"),
    (Param("int", 1, "", minimum=1), 0, "must be >= 1"),
    (Param("bool", False, ""), "yes", "expected true or false, got string 'yes'"),
    (Param("string", "w", "", nonempty=True), "  ", "must not be empty"),
    (Param("string", "a", "", choices=("a", "b")), "c", "'c' is not one of ['a', 'b']"),
    (Param("string[]", ["a"], "", nonempty=True), [], "must not be empty"),
    (Param("string[]", None, ""), "a,b", "expected a list of strings"),
    (Param("double[]", None, ""), [1.0, math.inf], "every value must be finite"),
    (Param("double", 1.0, ""), None, "must be set")])
def test_param_refuses_with_a_reason(spec: Param, value, reason: str) -> None:
    with pytest.raises(ParameterError) as info:
        spec.check("p", value)
    assert str(info.value) == f"parameter p: {reason}" or reason in str(info.value), str(info.value)
    assert info.value.name == "p"


# ------------------------------------------------------------------------- bounded text
def test_text_is_bounded() -> None:
    huge = "n" * 100_000
    assert len(shorten(huge)) == 200 and shorten(huge).endswith("…")
    assert shorten("a\nb   c") == "a b c"
    assert len(short_name(huge)) < 60 and "100000 chars" in short_name(huge)
    assert short_name("close") == "'close'"
    assert short_list(list("abcdefg"), 3) == "['a', 'b', 'c', … +4 more]"


def test_rejection_reasons_are_short() -> None:
    from trussbot_ros.actuation import TendonLimits, validate_command

    limits = TendonLimits(("a", "b"), *[__import__("numpy").array(v) for v in ([0.0, 0.0], [1.0, 1.0], [0.5, 0.5])])
    for names, lengths in ((["x" * 100_000], [0.1]), ([f"bad{k}" * 50 for k in range(500)], [0.1] * 500),
                           (["a", "a"] * 3, [0.1] * 6), (["a"] * 1 + [""] * 300, [0.1] * 301)):
        result = validate_command(names, lengths, limits)
        assert not result.accepted and 0 < len(result.reason) <= 200, result.reason
    assert "unknown tendon(s) ['xxx" in validate_command(["x" * 100_000], [0.1], limits).reason


def test_throttle_holds_back_repeats_and_counts_them() -> None:
    out: list[str] = []
    now = [0.0]
    throttle = Throttle(out.append, period=1.0, clock=lambda: now[0])
    for _ in range(50):
        throttle("k", "rejected")
    throttle("other", "different")
    throttle.flush()                                           # within the period: nothing
    now[0] = 1.5
    throttle("k", "rejected again")
    assert out == ["rejected", "different", "rejected again (49 more like this in the last 1.5 s)"]
    for k in range(30):                                        # a burst, then silence
        throttle("k", f"burst {k}")
    now[0] = 2.0
    throttle.flush()
    assert out[3:] == []
    now[0] = 2.6
    throttle.flush()
    assert out[3:] == ["burst 29 (and 29 more like this in the last 1.1 s)"]
    throttle.flush()
    assert len(out) == 4


# ------------------------------------------------------------------------- params files
def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "params.yaml"
    path.write_text(text)
    return path


def test_params_file_checks(tmp_path: Path) -> None:
    good = _write(tmp_path, "sim_node:\n  ros__parameters:\n    rate_factor: 2.0\n/**:\n  ros__parameters:\n"
                            "    use_sim_time: true\nother:\n  ros__parameters:\n    x: 1\n")
    assert check_params_files("sim_node", ["--ros-args", "--params-file", str(good)]) == {
        "rate_factor": str(good), "use_sim_time": str(good)}
    assert check_params_files("sim_node", ["--ros-args", "--params-file", str(good), "-p", "rate_factor:=3"]) == {
        "use_sim_time": str(good)}
    bad = _write(tmp_path, "sim_node:\n  ros__parameters:\n    start_paused: [1\n")
    with pytest.raises(ValueError, match=r"params.yaml: not valid YAML \(line 4, column 1\)"):
        check_params_files("sim_node", ["--ros-args", "--params-file", str(bad)])
    flat = _write(tmp_path, "sim_node:\n  rate_factor: 2.0\n")
    with pytest.raises(ValueError, match="expected 'ros__parameters:'"):
        check_params_files("sim_node", ["--ros-args", "--params-file", str(flat)])
    with pytest.raises(ValueError, match=r"missing\.yaml: cannot read the parameters file"):
        check_params_files("sim_node", ["--ros-args", "--params-file", str(tmp_path / "missing.yaml")])


@pytest.mark.parametrize(("text", "expected"), [
    ("sim_node:\n  ros__parameters:\n    start_paused: \"yes\"\n",
     "sim_node: {file}: parameter start_paused: expected true or false, got string 'yes'"),
    ("sim_node:\n  ros__parameters:\n    start_paused: [1\n",
     "sim_node: {file}: not valid YAML (line 4, column 1): expected ',' or ']', but got '<stream end>'"),
    ("sim_node:\n  ros__parameters:\n    config: ringg\n",
     "sim_node: ringg: field '<file>': no such file; a configuration is one of " + ", ".join(config_names())
     + " or the path to a YAML file"),
])
def test_start_up_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str,
                                      expected: str) -> None:
    from trussbot_ros import sim_node

    path = _write(tmp_path, text)
    assert sim_node.main(["--ros-args", "--params-file", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.strip() == expected.format(file=path), err
    assert "Traceback" not in err


@pytest.mark.parametrize(("module", "args", "fragment"), [
    ("gait_node", ["-p", "step_duration:=-2.0"], "gait_node: parameter step_duration: must be >= 0, got -2"),
    ("sim_node", ["-p", "frame_id:=''"], "sim_node: parameter frame_id: must not be empty"),
    ("sim_node", ["-p", "rate_factor:=true"], "sim_node: parameter rate_factor: expected a number, got bool True"),
    ("sim_node", ["-p", "publish_every:=2.5"], "sim_node: parameter publish_every: expected an integer, got double 2.5"),
    ("actuation_node", ["-p", "config:=ringg"], "a configuration is one of chain, ring, gripper"),
    ("sim_node", ["-p", "oops"], "sim_node: bad ROS arguments: Couldn't parse parameter override rule: '-p oops'"),
])
def test_invalid_values_are_refused_with_a_reason(capsys: pytest.CaptureFixture[str], module: str, args: list[str],
                                                  fragment: str) -> None:
    import importlib

    main = importlib.import_module(f"trussbot_ros.{module}").main
    assert main(["--ros-args", *args]) == 2
    err = capsys.readouterr().err
    assert fragment in err and err.count("\n") == 1, err


def test_unknown_parameters_are_warned_about(tmp_path: Path, rclpy_context) -> None:
    from trussbot_ros.node_common import warn_unknown_overrides
    from trussbot_ros.sim_node import PARAMETERS, SimNode

    path = _write(tmp_path, "sim_node:\n  ros__parameters:\n    rate_factr: 2.0\n    config: gripper\n")
    node = SimNode(context=rclpy_context, cli_args=["--ros-args", "--params-file", str(path), "-p", "qos_overrides./x:=1"])
    try:
        assert warn_unknown_overrides(node, PARAMETERS) == ["rate_factr"]
        assert node.rate_factor == 1.0
    finally:
        node.destroy_node()


# ------------------------------------------------------------------------------- --help
@pytest.mark.parametrize("exe", ENTRY_POINTS)
def test_help_prints_usage_with_parameters_topics_and_services(exe: str, capsys: pytest.CaptureFixture[str]) -> None:
    import importlib

    module = importlib.import_module(f"trussbot_ros.{exe}")
    for flags in (["--help"], ["--ros-args", "--help"], ["-h"], ["--ros-args", "-p", "config:=gripper", "--help"]):
        assert module.main(flags) == 0
        captured = capsys.readouterr()
        assert "usage:" in captured.out and captured.err == ""
    out = captured.out
    for name, spec in module.PARAMETERS.items():
        assert f"  {name} " in out and spec.kind in out and spec.description.split()[0] in out
        if spec.unit:
            assert spec.unit in out
    for interface in module.INTERFACES:
        assert interface.name in out and interface.type in out and interface.qos in out


@pytest.mark.parametrize("exe", ["bag_recorder", "sim_node"])
def test_help_as_a_process_exits_0_and_starts_nothing(tmp_path: Path, exe: str, ros_env: dict[str, str]) -> None:
    flags = ["--help"] if exe == "bag_recorder" else ["--ros-args", "--help"]
    proc = subprocess.run([str(Path(sys.executable).parent / exe), *flags], capture_output=True, text=True,
                          timeout=60, cwd=tmp_path, env=ros_env, stdin=subprocess.DEVNULL, check=False)
    assert proc.returncode == 0 and proc.stdout.startswith("usage:"), proc.stderr
    assert "Traceback" not in proc.stderr
    assert list(tmp_path.iterdir()) == []                        # bag_recorder made no bag folder


def test_docs_list_every_topic_with_its_qos() -> None:
    """docs/ros-nodes.md's QoS table names every topic a node uses, with the depth in the code."""
    import importlib

    docs = (REPO / "docs" / "ros-nodes.md").read_text()
    table = docs[docs.index("## Topics and their QoS"):docs.index("## Parameters")]
    rows = {line.split("|")[1].strip().strip("`"): line for line in table.splitlines() if line.startswith("| `")}
    for exe in ENTRY_POINTS:
        for interface in importlib.import_module(f"trussbot_ros.{exe}").INTERFACES:
            if interface.kind == "srv" or interface.name.startswith("<"):
                continue
            assert interface.name in rows, (exe, interface.name)
            depth = interface.qos.split("depth ")[-1]
            assert depth in rows[interface.name], (exe, interface.name, depth)

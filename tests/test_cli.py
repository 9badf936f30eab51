"""Command-line errors: exit code 2 and one clear line, no traceback."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest


def _run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "qpfinger.cli", *args],
        capture_output=True,
        text=True,
        check=False,
        cwd=cwd,
        timeout=300,
    )


def _assert_clean_error(out: subprocess.CompletedProcess[str], *needles: str) -> None:
    assert out.returncode == 2, (out.returncode, out.stderr)
    assert "Traceback" not in out.stderr
    lines = [x for x in out.stderr.strip().splitlines() if x]
    assert len(lines) == 1, out.stderr
    for n in needles:
        assert n in lines[0], lines[0]


def test_unknown_suite(tmp_path: Path) -> None:
    _assert_clean_error(
        _run("compare", "--suite", str(tmp_path / "nope.toml")), "nope.toml", "not found"
    )


def test_unknown_formulation(tmp_path: Path) -> None:
    _assert_clean_error(
        _run("compare", "--formulation", "nope.toml", "--out", str(tmp_path)), "nope.toml"
    )


def test_malformed_suite(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[[scenario]\n")
    _assert_clean_error(
        _run("compare", "--suite", str(bad), "--out", str(tmp_path)), "not valid TOML"
    )


def test_formulation_with_unknown_controller(tmp_path: Path) -> None:
    f = tmp_path / "f.toml"
    f.write_text('controller = "magic"\n')
    _assert_clean_error(
        _run("compare", "--formulation", str(f), "--out", str(tmp_path)), "paper_proportional", "qp"
    )


@pytest.mark.parametrize("jobs", ["0", "-3"])
def test_bad_jobs(tmp_path: Path, jobs: str) -> None:
    _assert_clean_error(_run("compare", "--jobs", jobs, "--out", str(tmp_path)), "--jobs")


def test_run_unknown_scenario(tmp_path: Path) -> None:
    _assert_clean_error(
        _run(
            "run",
            "default.toml",
            "--scenario",
            "nope",
            "--formulation",
            "paper_proportional.toml",
            "--out",
            str(tmp_path),
        ),
        "unknown scenario",
        "index_flat_pad",
    )


def test_debug_shows_the_traceback(tmp_path: Path) -> None:
    out = _run("--debug", "compare", "--suite", str(tmp_path / "nope.toml"))
    assert out.returncode != 0 and "Traceback" in out.stderr


UNWRITABLE = "/proc/qpfinger-cannot-be-here"
"""A place no process may create anything in, root included (procfs)."""

RUN = ["run", "regression.toml", "--scenario", "reg_index_flat_pad"]
RUN += ["--formulation", "paper_proportional.toml"]
EVAL_SET = str(Path(__file__).parents[1] / "qpfinger" / "stability" / "models" / "eval_small.npz")


def _paths(tmp_path: Path) -> dict[str, str]:
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    npz_dir = tmp_path / "data.npz"
    npz_dir.mkdir(exist_ok=True)
    return {"FILE": str(a_file), "DIR": str(tmp_path), "NPZDIR": str(npz_dir)}


PATH_CASES = [
    (["compare", "--out", "FILE"], "is a file, not a folder"),
    (["compare", "--out", "FILE/run"], "is a file, not a folder"),
    (["compare", "--out", UNWRITABLE], "cannot be created"),
    (["compare", "--out", "DIR/r", "--json", "DIR"], "is a folder, not a file"),
    (["compare", "--out", "DIR/r", "--json", "FILE/m.json"], "is a file, not a folder"),
    (["compare", "--out", "DIR/r", "--json", f"{UNWRITABLE}/m.json"], "cannot be created"),
    (["compare", "--out", "DIR/r", "--json", "/proc/m.json"], "not writable"),
    (["compare", "--resume", "FILE"], "is a file, not a run folder"),
    (["compare", "--resume", "DIR/nope"], "no such run folder"),
    (["compare", "--resume", "/proc"], "not writable"),
    ([*RUN, "--out", "FILE"], "is a file, not a folder"),
    ([*RUN, "--out", UNWRITABLE, "--video"], "cannot be created"),
    (["stability", "generate", "--episodes", "1", "--out", "NPZDIR"], "is a folder, not a file"),
    (["stability", "generate", "--episodes", "1", "--out", "FILE/d.npz"], "is a file"),
    (["stability", "generate", "--episodes", "1", "--out", "/proc/d.npz"], "not writable"),
    (["stability", "train", "--data", EVAL_SET, "--out", "DIR"], "is a folder, not a file"),
    (["stability", "train", "--data", EVAL_SET, "--out", "/proc/m.json"], "not writable"),
    (["stability", "train", "--rebuild-default", "--keep-data", "NPZDIR"], "is a folder"),
]


@pytest.mark.parametrize(("argv", "needle"), PATH_CASES, ids=[" ".join(c[0]) for c in PATH_CASES])
def test_a_bad_output_path_is_one_line_and_exit_2(
    argv: list[str], needle: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Every path argument: a file where a folder is needed, a folder where a file is needed,
    or a place that cannot be written ends with one line and exit 2, before anything runs."""
    from qpfinger.cli import main

    paths = _paths(tmp_path)
    args = []
    for a in argv:
        for key, value in paths.items():
            a = a.replace(key, value) if a.startswith(key) else a
        args.append(a)
    before = sorted(p.name for p in tmp_path.rglob("*"))
    assert main(args) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert needle in lines[0], lines[0]
    assert sorted(p.name for p in tmp_path.rglob("*")) == before  # nothing written


def test_run_reports_the_identified_joint_friction_in_one_line() -> None:
    from qpfinger.experiments.cli import friction_line

    report = {"final": {"coulomb": [0.006, float("nan"), float("nan"), float("nan")],
                        "viscous": [0.01, 0.002, float("nan"), float("nan")],
                        "offset": [0.004, -0.003, float("nan"), float("nan")],
                        "converged": [True, False, False, False],
                        "one_way": [False, True, False, False],
                        "samples": [300, 25, 3, 0]}}  # fmt: skip
    line = friction_line(report)
    assert "\n" not in line and line.strip().startswith("joint_friction:")
    assert "j0 Fc 6.0 mN m" in line and "j1 one way: b - Fc -3.0 mN m" in line
    assert "j2 not identified (3 samples)" in line
    assert friction_line(None).endswith("not identified")


def test_version_and_the_names_of_both_entry_points(capsys: pytest.CaptureFixture[str]) -> None:
    from qpfinger import cli
    from qpfinger.resources import package_version

    version = package_version("qpfinger")
    for entry, prog in ((cli.main, "qpfinger"), (cli.compare_main, "compare-controllers")):
        with pytest.raises(SystemExit) as stop:
            entry(["--version"])
        out = capsys.readouterr()
        assert stop.value.code == 0, out.err
        assert out.out.strip() == f"{prog} {version}"
    with pytest.raises(SystemExit):
        cli.compare_main(["--help"])
    helptext = capsys.readouterr().out
    assert helptext.startswith("usage: compare-controllers ") and "--resume" in helptext


@pytest.mark.parametrize(
    ("args", "needles"),
    [
        (["run"], ["qpfinger run: error:", "required: suite", "qpfinger run --help"]),
        (["bogus"], ["invalid choice: 'bogus'", "'compare'"]),
        (["calibrate", "collect", "--finger"], ["--finger: expected one argument"]),
        (["sweep", "--workers", "x"], ["--workers: invalid int value"]),
    ],
)
def test_usage_errors_are_one_line(args: list[str], needles: list[str]) -> None:
    """argparse's own errors too: one line naming the problem and --help, not the usage."""
    _assert_clean_error(_run(*args), *needles)


def test_range_errors_name_the_unit_and_a_readable_bound(tmp_path: Path) -> None:
    suite = tmp_path / "bad.toml"
    suite.write_text(
        'name = "b"\n[[scenario]]\nname = "x"\nfinger = "index"\nduration = 2.0\n'
        "approach = { q_contact = [0.0, 0.6, 0.6, 0.5] }\n"
        "target = { angle = 2.0, normal_force = 5 }\n"
    )
    out = _run("run", str(suite), "--scenario", "x", "--formulation", "qp_direction")
    _assert_clean_error(
        out,
        "target.angle must be <= 1.5708 rad (pi/2) (got 2.0 rad)",
        "target.normal_force must be <= 3 N (got 5 N)",
    )
    assert "1.5707963267948966" not in out.stderr

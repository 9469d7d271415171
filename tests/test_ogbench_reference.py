"""benchmarks/ogbench_reference.py refuses bad arguments before any work, naming the flag; no JAX runs here."""

from __future__ import annotations

import pathlib
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "benchmarks"))

from ogbench_reference import parse_args, resolve_impls, worker_env  # noqa: E402


@pytest.fixture
def checkout(tmp_path: pathlib.Path) -> pathlib.Path:
    """A stand-in OGBench checkout (root/impls/agents/hiql.py) and a venv with a python file."""
    (tmp_path / "ogbench" / "impls" / "agents").mkdir(parents=True)
    (tmp_path / "ogbench" / "impls" / "agents" / "hiql.py").write_text("")
    (tmp_path / "venv" / "bin").mkdir(parents=True)
    (tmp_path / "venv" / "bin" / "python").write_text("")
    return tmp_path


def refused(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit) as exc:
        parse_args(argv)
    assert exc.value.code == 2
    return capsys.readouterr().err


def test_accepts_root_or_impls(checkout: pathlib.Path) -> None:
    impls = checkout / "ogbench" / "impls"
    assert resolve_impls(checkout / "ogbench") == impls == resolve_impls(impls)
    args = parse_args(["--ogbench", str(checkout / "ogbench"), "--venv", str(checkout / "venv"), "--threads", "1"])
    assert args.impls == impls


def test_missing_impls(checkout: pathlib.Path, capsys: pytest.CaptureFixture[str]) -> None:
    err = refused(["--ogbench", str(checkout / "nowhere"), "--venv", str(checkout / "venv")], capsys)
    assert "--ogbench: expected an OGBench checkout or its impls/ folder" in err and "no such folder" in err
    err = refused(["--ogbench", str(checkout), "--venv", str(checkout / "venv")], capsys)  # a folder, no hiql.py
    assert "--ogbench:" in err and "without agents/hiql.py" in err


def test_bare_git_directory(checkout: pathlib.Path, capsys: pytest.CaptureFixture[str]) -> None:
    bare = checkout / "repo.git"
    (bare / "objects").mkdir(parents=True)
    (bare / "HEAD").write_text("ref: refs/heads/main\n")
    err = refused(["--ogbench", str(bare), "--venv", str(checkout / "venv")], capsys)
    assert "--ogbench:" in err and "bare git directory" in err and "archive HEAD impls" in err


def test_missing_venv_python(checkout: pathlib.Path, capsys: pytest.CaptureFixture[str]) -> None:
    venv = checkout / "novenv"
    err = refused(["--ogbench", str(checkout / "ogbench"), "--venv", str(venv)], capsys)
    assert "--venv:" in err and f"python -m venv {venv} && {venv}/bin/pip install jax jaxlib flax" in err


def test_counts(checkout: pathlib.Path, capsys: pytest.CaptureFixture[str]) -> None:
    base = ["--ogbench", str(checkout / "ogbench"), "--venv", str(checkout / "venv")]
    assert "--steps: expected a positive count" in refused(base + ["--steps", "0"], capsys)
    assert "--threads: expected counts from 1 to" in refused(base + ["--threads", "0"], capsys)


def test_worker_env_threads(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=8")  # the shell's own: replaced
    one, two = worker_env(1), worker_env(2)
    assert "--xla_cpu_multi_thread_eigen=false" in one["XLA_FLAGS"] and one["OMP_NUM_THREADS"] == "1"
    assert two["XLA_FLAGS"] == "--xla_force_host_platform_device_count=1" and two["OMP_NUM_THREADS"] == "2"
    assert "PYTHONPATH" not in one and one["JAX_PLATFORMS"] == "cpu"

"""train.numerics: the flags portable numerics pin, that the setting decides a run only when it
is portable (so runs recorded before it existed still count as trained), what a run records of
its numerics, and that portable runs trained in processes that see different host ISAs (XLA's
for JAX, torch's for stable-baselines3) give the same artifact byte for byte."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import zipfile
from dataclasses import replace
from pathlib import Path

import pytest

from envs import numerics
from envs.settings import SettingError
from orchestrator.config import load_config
from orchestrator.train_runs import _already_trained, _job_config
from workloads.learners.shared.train_settings import deciding_settings

ROOT = Path(__file__).resolve().parent.parent
TINY = load_config(["configs/quick.yaml", "tests/tiny.yaml"])


def test_portable_xla_flags_come_first_and_replace_the_isa_cap_the_host_shows():
    flags = numerics.xla_flags("--xla_cpu_max_isa=AVX512 --xla_dump_to=/tmp/x", numerics.PORTABLE)

    assert flags.split()[: len(numerics.PORTABLE_XLA_FLAGS)] == list(numerics.PORTABLE_XLA_FLAGS)
    assert "AVX512" not in flags
    assert flags.endswith("--xla_dump_to=/tmp/x")


def test_an_isa_cap_below_the_portable_pin_is_refused_naming_it():
    with pytest.raises(numerics.NumericsError, match="xla_cpu_max_isa=AVX,"):
        numerics.xla_flags("--xla_cpu_max_isa=AVX", numerics.PORTABLE)


def test_native_numerics_leave_xla_flags_as_the_environment_gave_them():
    assert numerics.xla_flags("--xla_cpu_max_isa=AVX", numerics.NATIVE) == "--xla_cpu_max_isa=AVX"


def test_an_unknown_numerics_setting_is_refused_naming_the_choices():
    with pytest.raises(SettingError, match="numerics must be one of native, portable"):
        replace(TINY.train, numerics="fast")


def test_numerics_decide_a_run_only_when_portable():
    native = deciding_settings(dict(TINY.train.items()), "ppo")
    portable = deciding_settings(dict(replace(TINY.train, numerics="portable").items()), "ppo")

    assert "numerics" not in native
    assert portable["numerics"] == "portable"


class RecordedRun:
    """A finished run whose record is `record` (as TrainingRun.decided_by reads it)."""

    def __init__(self, record: dict) -> None:
        self.record = record

    def decided_by(self) -> dict:
        return self.record


def test_a_run_recorded_before_numerics_existed_counts_as_trained_natively_not_portably():
    before = _job_config(TINY, None, "ppo")
    before["train"] = {key: value for key, value in before["train"].items() if key != "numerics"}
    portable = replace(TINY, train=replace(TINY.train, numerics="portable"))

    assert _already_trained(RecordedRun(before), _job_config(TINY, None, "ppo"), "ppo")
    assert not _already_trained(RecordedRun(before), _job_config(portable, None, "ppo"), "ppo")


def test_a_process_that_loaded_torch_cannot_switch_to_portable_numerics(monkeypatch):
    import torch  # noqa: F401  (loaded, as in this test process)

    monkeypatch.delenv(numerics.ENV_VAR, raising=False)
    with pytest.raises(numerics.NumericsError, match="already loaded .*torch.* new process"):
        numerics.enter(numerics.PORTABLE)
    assert numerics.ENV_VAR not in os.environ


def test_the_record_names_the_setting_cpu_and_versions():
    record = numerics.record()

    assert record["setting"] == numerics.process_numerics()
    assert set(record["versions"]) == {"jax", "jaxlib", "torch", "numpy"}
    assert record["cpu_model"] and record["machine"]


PPO_OVERLAY = """\
train:
  backend: jax
  numerics: {numerics}
  timesteps: 800
  eval_freq: 400
"""
DQN_OVERLAY = """\
train:
  numerics: {numerics}
"""
"""tests/tiny.yaml's DQN on stable-baselines3 (torch), 600 steps, of which 400 learn."""
OLDER_CPU_FOR_TORCH = {"ATEN_CPU_CAPABILITY": "default", "ONEDNN_MAX_CPU_ISA": "SSE41", "MKL_CBWR": "COMPATIBLE"}
"""An environment in which torch's ATen, oneDNN and MKL pick the kernels of an x86-64 CPU
older than AVX2 (their defaults without it: the host's best)."""


def train_in_a_fresh_process(
    tmp_path: Path, name: str, setting: str, host_env: dict[str, str], learner: str = "ppo"
) -> Path:
    """A tiny run of `learner` (JAX PPO, or DQN on torch) trained by `evodemo train --no-ray` in
    a new process started with `host_env` (what its libraries read to see the host: XLA_FLAGS'
    ISA cap for XLA, the variables of OLDER_CPU_FOR_TORCH for torch) and its own empty
    compilation cache (so that no program compiled by another process is loaded); its run
    directory."""
    overlay = tmp_path / f"{name}.yaml"
    overlay.write_text((PPO_OVERLAY if learner == "ppo" else DQN_OVERLAY).format(numerics=setting))
    inherited = (numerics.ENV_VAR, "XLA_FLAGS", *numerics.PORTABLE_TORCH_ENV)
    env = {key: value for key, value in os.environ.items() if key not in inherited}
    env |= {**host_env, "JAX_COMPILATION_CACHE_DIR": str(tmp_path / f"{name}-cache"), "PYTHONPATH": str(ROOT)}
    out = tmp_path / name
    command = ["-m", "orchestrator.cli", "train", "--config", "configs/quick.yaml", "--config", "tests/tiny.yaml"]
    command += ["--config", str(overlay), "--algo", learner, "--out", str(out), "--no-ray"]
    subprocess.run([sys.executable, *command], cwd=ROOT, env=env, check=True, capture_output=True)
    return out / learner / "run-0"


@pytest.fixture(scope="module")
def portable_runs(tmp_path_factory):
    """Portable runs in a process whose host shows AVX2 only and in one that shows AVX-512."""
    tmp_path = tmp_path_factory.mktemp("numerics")
    return [
        train_in_a_fresh_process(
            tmp_path, f"portable-{isa}", numerics.PORTABLE, {"XLA_FLAGS": f"--xla_cpu_max_isa={isa}"}
        )
        for isa in ("AVX2", "AVX512")
    ]


@pytest.mark.slow
def test_portable_runs_under_different_host_isas_give_the_same_artifact_byte_for_byte(portable_runs):
    on_avx2, on_avx512 = portable_runs

    assert (on_avx2 / "jax_params.npz").read_bytes() == (on_avx512 / "jax_params.npz").read_bytes()
    assert (on_avx2 / "learning_curve.csv").read_text().count("\n") > 1


@pytest.mark.slow
def test_a_portable_run_records_its_numerics_and_the_pinned_flags(portable_runs):
    record = json.loads((portable_runs[0] / "metrics.json").read_text())["numerics"]

    assert record["setting"] == "portable"
    assert record["environment"]["XLA_FLAGS"].startswith(" ".join(numerics.PORTABLE_XLA_FLAGS))
    assert record["environment"]["MKL_CBWR"] == numerics.PORTABLE_TORCH_ENV["MKL_CBWR"]


@pytest.mark.slow
def test_native_runs_record_the_isa_their_host_showed(tmp_path):
    """Under native numerics XLA compiles for the ISA the host shows, so runs of other hosts may
    differ in the last bits of their floats, and training amplifies them (PPO on the paper's
    settings departed after 90,000 steps, docs/reproducibility.md); what holds on one machine
    is that each run records what it saw."""
    run = train_in_a_fresh_process(tmp_path, "native-avx2", numerics.NATIVE, {"XLA_FLAGS": "--xla_cpu_max_isa=AVX2"})
    record = json.loads((run / "metrics.json").read_text())["numerics"]

    assert record["setting"] == "native"
    assert record["environment"]["XLA_FLAGS"].startswith("--xla_cpu_max_isa=AVX2 ")
    assert "MKL_CBWR" not in record["environment"]


def policy_weights(run: Path) -> bytes:
    """The bytes of the weights in a stable-baselines3 run's model.zip (its policy.pth, written
    by torch.save; the zip's own entries carry the time they were written)."""
    with zipfile.ZipFile(run / "model.zip") as archive:
        return archive.read("policy.pth")


def eval_curve(run: Path) -> list[tuple[str, str]]:
    """(timesteps, mean eval return) of a run's learning curve, without its wall times."""
    with (run / "learning_curve.csv").open() as curve:
        return [(row["timesteps"], row["eval_mean"]) for row in csv.DictReader(curve)]


@pytest.fixture(scope="module")
def torch_runs(tmp_path_factory):
    """Tiny DQN runs on torch in fresh processes, {(numerics, host): run directory}: host
    "plain" lets torch see this CPU, "older" starts the process with OLDER_CPU_FOR_TORCH."""
    tmp_path = tmp_path_factory.mktemp("torch-numerics")
    hosts = {"plain": {}, "older": OLDER_CPU_FOR_TORCH}
    return {
        (setting, host): train_in_a_fresh_process(tmp_path, f"{setting}-{host}", setting, env, learner="dqn")
        for setting in numerics.NUMERICS
        for host, env in hosts.items()
    }


@pytest.mark.slow
def test_portable_torch_runs_whose_host_shows_another_cpu_give_the_same_weights_byte_for_byte(torch_runs):
    plain, older = torch_runs[numerics.PORTABLE, "plain"], torch_runs[numerics.PORTABLE, "older"]

    assert policy_weights(plain) == policy_weights(older)
    assert eval_curve(plain) == eval_curve(older) and len(eval_curve(plain)) == 2


@pytest.mark.slow
def test_portable_torch_runs_record_the_pinned_kernel_level_whatever_their_host_showed(torch_runs):
    for host in ("plain", "older"):
        record = json.loads((torch_runs[numerics.PORTABLE, host] / "metrics.json").read_text())["numerics"]

        assert record["torch_cpu_capability"] == "AVX2"
        assert record["environment"].items() >= numerics.PORTABLE_TORCH_ENV.items()


@pytest.mark.slow
def test_native_torch_runs_record_the_kernel_level_their_host_showed(torch_runs):
    """Under native numerics torch picks its kernels by what the process sees of the CPU, so a
    run where it sees an older one trains with other kernels, whose floats may differ in their
    last bits (at this size the weights may still agree: that is not what holds); what holds is
    that each run records the level it trained at."""
    plain = json.loads((torch_runs[numerics.NATIVE, "plain"] / "metrics.json").read_text())["numerics"]
    older = json.loads((torch_runs[numerics.NATIVE, "older"] / "metrics.json").read_text())["numerics"]

    assert older["torch_cpu_capability"] == "DEFAULT"
    assert older["environment"].items() >= OLDER_CPU_FOR_TORCH.items()
    assert plain["torch_cpu_capability"] in ("AVX2", "AVX512")
    assert not plain["environment"].keys() & OLDER_CPU_FOR_TORCH.keys()


def write_metrics(folder: Path, learner: str, run: int, setting: str | None) -> None:
    run_dir = folder / "models" / learner / f"run-{run}"
    run_dir.mkdir(parents=True)
    record = {"numerics": {"setting": setting}} if setting else {}
    (run_dir / "metrics.json").write_text(json.dumps({"learner": learner, **record}))


def test_compare_names_a_learner_whose_runs_trained_under_other_numerics_on_each_side(tmp_path):
    from orchestrator.comparison import numerics_differences

    write_metrics(tmp_path / "a", "ppo", 0, None)  # recorded before the setting: native
    write_metrics(tmp_path / "a", "dqn", 0, "native")
    write_metrics(tmp_path / "b", "ppo", 0, "portable")
    write_metrics(tmp_path / "b", "dqn", 0, "native")

    notes = numerics_differences(tmp_path / "a", tmp_path / "b", [("ppo", "ppo"), ("dqn", "dqn")])

    assert notes == [{"agent": "ppo", "a": ["native"], "b": ["portable"]}]


def test_going_on_from_a_published_study_under_other_numerics_is_refused_naming_the_setting():
    from orchestrator.errors import UserError
    from orchestrator.results_export import check_restorable

    published = load_config(["results/quick/config.yaml"])
    portable = replace(published, train=replace(published.train, numerics="portable"))

    check_restorable("results/quick", published)
    with pytest.raises(UserError, match=r'train\.numerics \("native" there, "portable" here\)'):
        check_restorable("results/quick", portable)


def test_portable_numerics_are_refused_on_a_cpu_without_avx2_naming_what_it_lacks(tmp_path, monkeypatch):
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("model name\t: Old CPU\nflags\t\t: fpu sse sse2 sse4_2 avx\n")
    monkeypatch.setattr(numerics, "CPUINFO", cpuinfo)

    with pytest.raises(numerics.NumericsError, match=r"\(Old CPU\) lacks avx2, fma"):
        numerics.xla_flags("", numerics.PORTABLE)

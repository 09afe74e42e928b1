"""Folders from elsewhere: results folders and run directories that are damaged, hostile or
wrong never destroy data, write outside themselves, or run code. Each case is a copy of
results/quick with one thing changed, given to the command a new user would run."""

from __future__ import annotations

import base64
import hashlib
import json
import os
import re
import shutil
import zipfile
from pathlib import Path

import cloudpickle
import pytest
import torch

import envs
from envs.params import PlantParams
from orchestrator.cli import main
from workloads.artifacts import SB3_MODEL_FILE, AgentLoadError, write_agent_metadata
from workloads.evaluation.benchmark import AgentSpec
from workloads.folder_files import ForeignFileError, save_whole
from workloads.learners.shared.loading import load_agent
from workloads.search.ga import GAConfig

REPO = Path(__file__).resolve().parents[1]
QUICK = REPO / "results" / "quick"
RUN = "models/dqn/run-0"


@pytest.fixture
def folder(tmp_path) -> Path:
    """A copy of the shipped results folder of the quick study."""
    shutil.copytree(QUICK, tmp_path / "F")
    return tmp_path / "F"


def _contents(root: Path) -> dict[str, str]:
    """{path: sha256} of every file below `root` (links by their target's name)."""
    found = {}
    for path in sorted(root.rglob("*")):
        relative = path.relative_to(root).as_posix()
        if path.is_symlink():
            found[relative] = f"-> {os.readlink(path)}"
        elif path.is_file():
            found[relative] = hashlib.sha256(path.read_bytes()).hexdigest()
    return found


def _refused(argv: list[str], message: str, capsys) -> str:
    """Run the command line; it must exit 2 with one line holding `message`."""
    assert main([str(a) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and "internal error" not in err, err
    assert message in err, err
    return err


# Never destroy: a command never writes into one of its own inputs.


def test_export_into_its_own_source_is_refused_and_the_folder_is_left_whole(folder, capsys):
    before = _contents(folder)
    _refused(["export", folder, "--out", folder], "would write into its own input", capsys)
    assert _contents(folder) == before


def test_export_into_a_folder_inside_its_source_is_refused(folder, capsys):
    before = _contents(folder)
    _refused(["export", folder, "--out", folder / "again"], "lies inside or around RUN_DIR", capsys)
    assert _contents(folder) == before


def test_run_from_a_results_folder_into_itself_is_refused_before_anything_is_written(folder, capsys):
    before = _contents(folder)
    argv = ["run", "--config", REPO / "configs/quick.yaml", "--from", folder, "--out", folder, "--no-ray"]
    _refused(argv, "--out", capsys)
    assert _contents(folder) == before


def test_a_save_that_fails_leaves_the_old_file_whole_and_no_temporary_file(tmp_path):
    target = tmp_path / "bc_policy.pt"
    target.write_bytes(b"the old policy")

    def fails_half_way(path: Path) -> None:
        path.write_bytes(b"half of a")
        raise OSError("no space left on the device")

    with pytest.raises(OSError):
        save_whole(target, fails_half_way)
    assert target.read_bytes() == b"the old policy" and list(tmp_path.iterdir()) == [target]


def test_a_torch_artifact_saved_whole_has_the_bytes_of_one_saved_in_place(tmp_path):
    state = {"weight": torch.arange(4.0)}
    torch.save(state, tmp_path / "bc_policy.pt")
    (tmp_path / "whole").mkdir()
    save_whole(tmp_path / "whole/bc_policy.pt", lambda target: torch.save(state, target))
    assert (tmp_path / "whole/bc_policy.pt").read_bytes() == (tmp_path / "bc_policy.pt").read_bytes()


def test_a_results_folder_exported_again_keeps_its_rows_fingerprints_and_demonstrations(folder, tmp_path, capsys):
    assert main(["export", str(folder), "--out", str(tmp_path / "G")]) == 0
    again = json.loads((tmp_path / "G/export.json").read_text())
    original = json.loads((folder / "export.json").read_text())
    assert again["rows"] == original["rows"] and again["fingerprints"] == original["fingerprints"]
    assert (tmp_path / "G/demos.json").read_bytes() == (folder / "demos.json").read_bytes()
    assert (tmp_path / "G/demo_episodes.parquet").read_bytes() == (folder / "demo_episodes.parquet").read_bytes()


def test_an_export_names_its_source_by_the_folder_name_not_a_path_of_this_machine(folder, tmp_path, capsys):
    assert main(["export", str(folder), "--out", str(tmp_path / "G")]) == 0
    assert json.loads((tmp_path / "G/export.json").read_text())["source"] == "F"


def test_an_export_names_the_locations_of_its_records_relative_to_the_folder(folder, tmp_path, capsys):
    assert main(["export", str(folder), "--out", str(tmp_path / "G")]) == 0
    assert _machine_locations(tmp_path / "G") == []
    metrics = json.loads((tmp_path / "G/models/ppobc/run-0/metrics.json").read_text())
    assert (metrics["demonstrations"]["store"], metrics["bc_run"]) == ("demos", "models/bc/run-0")


def test_a_tuning_study_export_names_its_directory_by_name_in_best_yaml(tmp_path, capsys):
    study = tmp_path / "tune-ga"
    shutil.copytree(REPO / "results/tune-ga", study)
    best = study / "best.yaml"
    best.write_text(best.read_text().replace("study in tune-ga", f"study in {study.resolve()}"))
    assert main(["export", str(study), "--out", str(tmp_path / "out")]) == 0
    assert _machine_locations(tmp_path / "out") == []
    assert "study in tune-ga (score" in (tmp_path / "out/best.yaml").read_text()


# An absolute path (after a start, a space, a quote, a bracket, '=' or ':') or a URI.
_MACHINE_LOCATION = re.compile(r"""(?:^|[\s"'(=:])/[\w.-]+/|\b[A-Za-z][\w+.-]*://""", re.MULTILINE)


def _machine_locations(root: Path) -> list[str]:
    """'file: text' of every absolute path or URI in the text records below `root`."""
    found = []
    for path in sorted(root.rglob("*")):
        if path.suffix in (".json", ".yaml", ".yml", ".csv", ".md") and path.is_file():
            found += [f"{path}: {m.group().strip()}" for m in _MACHINE_LOCATION.finditer(path.read_text())]
    return found


def test_no_shipped_results_folder_holds_a_location_of_the_machine_that_made_it():
    folders = sorted(p for p in (REPO / "results").iterdir() if (p / "export.json").is_file())
    assert folders, "no results folders found"
    found = [line for folder in folders for line in _machine_locations(folder)]
    assert found == [], found[:5]


# Stay inside: no read or write follows a link out of the folder.


def test_report_files_that_are_links_are_replaced_not_written_through(folder, tmp_path, capsys):
    names = ("report.md", "report.html", "summary.json")
    for name in names:
        (tmp_path / f"elsewhere-{name}").write_text("someone else's file")
        (folder / name).symlink_to(tmp_path / f"elsewhere-{name}")
    assert main(["report", str(folder)]) == 0
    for name in names:
        assert (tmp_path / f"elsewhere-{name}").read_text() == "someone else's file"
        assert not (folder / name).is_symlink() and (folder / name).stat().st_size > 0


def test_a_figures_folder_that_is_a_link_is_refused_and_nothing_is_drawn_elsewhere(folder, tmp_path, capsys):
    (tmp_path / "other").mkdir()
    (folder / "figures").symlink_to(tmp_path / "other")
    _refused(["report", folder], "figures: a symbolic link", capsys)
    assert list((tmp_path / "other").iterdir()) == []


def test_a_lease_that_is_a_link_is_refused_and_its_target_left_whole(folder, tmp_path, capsys):
    elsewhere = tmp_path / "elsewhere.txt"
    elsewhere.write_text("someone else's file")
    (folder / ".lease.json").symlink_to(elsewhere)
    _refused(["report", folder], ".lease.json: a symbolic link", capsys)
    assert elsewhere.read_text() == "someone else's file"


def test_a_run_record_that_is_a_link_to_a_private_file_is_never_exported(folder, tmp_path, capsys):
    private = tmp_path / "private.csv"
    private.write_text("secret\n")
    (folder / RUN / "learning_curve.csv").unlink()
    (folder / RUN / "learning_curve.csv").symlink_to(private)
    _refused(["export", folder, "--out", tmp_path / "G"], "learning_curve.csv: a symbolic link", capsys)
    assert not (tmp_path / "G").exists()


def test_a_run_record_that_is_a_link_is_not_taken_over_by_run_from(folder, tmp_path, capsys):
    private = tmp_path / "private.csv"
    private.write_text("secret\n")
    (folder / RUN / "learning_curve.csv").unlink()
    (folder / RUN / "learning_curve.csv").symlink_to(private)
    argv = ["run", "--config", REPO / "configs/quick.yaml", "--from", folder, "--out", tmp_path / "R", "--no-ray"]
    _refused(argv, "learning_curve.csv: a symbolic link", capsys)
    assert not (tmp_path / "R").exists()


# One judgement: report, compare, export and --from read a folder alike.


def _change_a_fingerprint(folder: Path) -> None:
    text = (folder / "export.json").read_text()
    (folder / "export.json").write_text(text.replace("11b365b5464e2a73", "11b365b5464e2a74"))


@pytest.mark.parametrize("command", ["report", "compare", "export", "run"])
def test_a_fingerprint_no_row_carries_is_refused_by_every_reader(command, folder, tmp_path, capsys):
    _change_a_fingerprint(folder)
    argv = {
        "report": ["report", folder],
        "compare": ["compare", folder, QUICK],
        "export": ["export", folder, "--out", tmp_path / "G"],
        "run": ["run", "--config", REPO / "configs/quick.yaml", "--from", folder, "--out", tmp_path / "R", "--no-ray"],
    }[command]
    err = _refused(argv, "names fingerprint '11b365b5464e2a74' for dqn run 0", capsys)
    assert "--force" in err
    assert not (tmp_path / "G").exists() and not (tmp_path / "R").exists()


def test_compare_refuses_a_folder_without_its_config_and_names_the_option_that_accepts_it(folder, capsys):
    (folder / "config.yaml").unlink()
    err = _refused(["compare", folder, QUICK], "config.yaml: missing", capsys)
    assert "--force" in err


@pytest.mark.parametrize("command", ["report", "benchmark"])
def test_two_run_folders_claiming_one_learner_and_run_are_refused_by_report_and_benchmark(
    command, folder, tmp_path, capsys
):
    shutil.copytree(folder / "models/dqn", folder / "models/dqn-copy")
    argv = {
        "report": ["report", folder],
        "benchmark": ["benchmark", "--config", folder / "config.yaml", "--models", folder / "models"],
    }[command]
    err = _refused([*argv, "--out", tmp_path / "B", "--no-ray"] if command == "benchmark" else argv, "says", capsys)
    assert "learner 'dqn', run 0, as" in err and "--force" in err
    assert not (tmp_path / "B").exists()


# --force: what the judgement doubts is accepted knowingly, each assumption said in one line.


def _assumed(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith("warning: --force: ")]


def test_with_force_a_fingerprint_no_row_carries_is_read_as_its_rows_fingerprint_by_every_reader(folder):
    from orchestrator.results_export import check_restorable, judge_folder
    from orchestrator.run_dir import RunDir

    _change_a_fingerprint(folder)
    forced = judge_folder(folder, force=True)
    assert forced.fingerprints == judge_folder(QUICK).fingerprints
    (line,) = forced.assumptions
    assert str(folder / "export.json") in line and "assumed its rows (fingerprint '11b365b5464e2a73')" in line
    config = RunDir.named(folder).config()
    assert check_restorable(folder, config, force=True).exported.fingerprints == forced.fingerprints


def test_report_with_force_reads_a_folder_whose_fingerprint_no_row_carries_and_says_what_it_assumed(folder, capsys):
    _change_a_fingerprint(folder)
    assert main(["report", str(folder), "--force"]) == 0
    (line,) = _assumed(capsys.readouterr().err)
    assert "names fingerprint '11b365b5464e2a74' for dqn run 0" in line and "assumed its rows" in line
    (dqn,) = [row for row in json.loads((folder / "summary.json").read_text())["agents"] if row["agent"] == "dqn"]
    assert (dqn["n_runs"], round(dqn["mean"], 2)) == (3, 14.28)  # leaving run 0 out gave 15.20


def test_export_with_force_records_the_fingerprint_its_rows_carry(folder, tmp_path, capsys):
    _change_a_fingerprint(folder)
    assert main(["export", str(folder), "--out", str(tmp_path / "G"), "--force"]) == 0
    assert len(_assumed(capsys.readouterr().err)) == 1
    assert (
        json.loads((tmp_path / "G/export.json").read_text())["fingerprints"]
        == json.loads((QUICK / "export.json").read_text())["fingerprints"]
    )


def test_compare_with_force_reads_a_folder_without_its_config_and_says_its_plant_is_not_checked(folder, capsys):
    (folder / "config.yaml").unlink()
    assert main(["compare", str(folder), str(QUICK), "--agents", "dqn", "--force"]) == 0
    out, err = capsys.readouterr()
    (line,) = _assumed(err)
    assert str(folder / "config.yaml") in line and "not checked" in line
    assert re.search(r"^dqn +14\.28 +14\.28 ", out, re.MULTILINE), out


def test_with_force_of_two_folders_claiming_one_run_the_layouts_is_read_and_the_other_left_out(folder, tmp_path):
    from orchestrator.results_export import judge_folder

    shutil.copytree(folder / RUN, folder / "models/dqn-copy/run-0")
    forced = judge_folder(folder, force=True)

    def runs(root: Path, judged) -> list[str]:
        return [Path(spec.run_dir).relative_to(root).as_posix() for spec in judged.models.learners]

    assert runs(folder, forced) == runs(QUICK, judge_folder(QUICK))
    assert forced.models.left_out == ("dqn-copy/run-0",)
    (line,) = forced.assumptions
    assert f"assumed {folder / 'models/dqn/run-0'} is that run and left {folder / 'models/dqn-copy/run-0'} out" in line


def test_export_with_force_leaves_out_the_second_claim_of_a_run(folder, tmp_path, capsys):
    shutil.copytree(folder / RUN, folder / "models/dqn-copy/run-0")
    assert main(["export", str(folder), "--out", str(tmp_path / "G"), "--force"]) == 0
    assert len(_assumed(capsys.readouterr().err)) == 1
    assert not (tmp_path / "G/models/dqn-copy").exists() and (tmp_path / "G/models/dqn/run-0/metrics.json").is_file()


# Damage is named: one line naming the file, before anything is written.


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[:100])


def _replace(text: str):
    return lambda path: path.write_text(text)


def _link_to_a_non_json_file(path: Path) -> None:
    path.unlink()
    (path.parent / "notes.txt").write_text("not json")
    path.symlink_to(path.parent / "notes.txt")


def _fifo(path: Path) -> None:
    path.unlink()
    os.mkfifo(path)


DAMAGED_FOLDERS = [
    (f"{RUN}/metrics.json", _replace("{not json"), "metrics.json: not JSON"),
    (f"{RUN}/metrics.json", _replace("[1, 2]"), "metrics.json: expected a JSON object"),
    (f"{RUN}/metrics.json", _link_to_a_non_json_file, "metrics.json: a symbolic link"),
    (f"{RUN}/learning_curve.parquet", _truncate, "learning_curve.parquet: not a whole Parquet file"),
    (f"{RUN}/learning_curve.csv", _fifo, "learning_curve.csv: not a regular file"),
    (f"{RUN}/agent.json", _replace("{"), "agent.json: not JSON"),
    (f"{RUN}/config.yaml", _replace('x: !!python/object/apply:os.system ["true"]\n'), "config.yaml: not plain YAML"),
    ("demo_episodes.parquet", _truncate, "demo_episodes.parquet: not a whole Parquet file"),
    ("demos.json", _truncate, "demos.json: not JSON"),
    ("export.json", _truncate, "export.json: not JSON"),
    ("export.json", _replace('{"format": 2, "source": "x", "fingerprints": 3}'), "its fingerprints are not a list"),
]


@pytest.mark.parametrize(
    "relative, damage, message",
    DAMAGED_FOLDERS,
    ids=[f"{c[0].rsplit('/', 1)[-1]}-{i}" for i, c in enumerate(DAMAGED_FOLDERS)],
)
def test_a_damaged_record_is_one_line_naming_it_before_the_report_writes_anything(
    relative, damage, message, folder, capsys
):
    damage(folder / relative)
    before = _contents(folder)
    _refused(["report", folder], message, capsys)
    assert _contents(folder) == before


def test_a_report_refused_for_a_damaged_record_completes_once_the_record_is_put_right(folder, capsys):
    record = folder / RUN / "metrics.json"
    record.write_text("{not json")
    _refused(["report", folder], "metrics.json: not JSON", capsys)
    shutil.copy2(QUICK / RUN / "metrics.json", record)
    assert main(["report", str(folder)]) == 0 and (folder / "report.md").is_file()


def test_a_damaged_run_record_is_one_line_naming_it_before_the_benchmark_writes_anything(folder, tmp_path, capsys):
    (folder / RUN / "metrics.json").write_text("{not json")
    argv = ["benchmark", "--config", folder / "config.yaml", "--models", folder / "models", "--out", tmp_path / "B"]
    _refused([*argv, "--seeds", "1-2", "--no-ray"], "metrics.json: not JSON", capsys)
    assert not (tmp_path / "B").exists()


def test_a_damaged_model_is_one_line_naming_it_before_the_benchmark_writes_anything(tmp_path, capsys):
    run_dir = _sb3_run(tmp_path / "models")
    _truncate(run_dir / SB3_MODEL_FILE)
    argv = ["benchmark", "--config", REPO / "configs/quick.yaml", "--models", tmp_path / "models"]
    err = _refused([*argv, "--out", tmp_path / "B", "--seeds", "1-2", "--no-ray"], "model.zip: damaged", capsys)
    assert str(run_dir / SB3_MODEL_FILE) in err and "retrain it" in err
    assert not (tmp_path / "B").exists()


def test_a_damaged_model_loaded_by_the_ray_workers_is_one_line_naming_it_before_anything_is_written(
    ray_local, tmp_path, capsys
):
    run_dir = _sb3_run(tmp_path / "models")
    _truncate(run_dir / SB3_MODEL_FILE)
    argv = ["benchmark", "--config", REPO / "configs/quick.yaml", "--models", tmp_path / "models"]
    err = _refused([*argv, "--out", tmp_path / "B", "--seeds", "1-2"], "model.zip: damaged", capsys)
    assert str(run_dir / SB3_MODEL_FILE) in err and "retrain it" in err
    assert not (tmp_path / "B").exists()


def test_benchmark_with_force_plays_the_run_the_layout_names_once_when_two_folders_claim_it(tmp_path, capsys):
    from orchestrator.benchmark_runs import read_results
    from orchestrator.store import ResultsStore

    run_dir = _sb3_run(tmp_path / "models/dqn", "run-0")
    shutil.copytree(run_dir, tmp_path / "models/dqn-copy/run-0")
    argv = ["benchmark", "--config", REPO / "configs/quick.yaml", "--models", tmp_path / "models"]
    assert main([str(a) for a in [*argv, "--out", tmp_path / "B", "--seeds", "1-2", "--no-ray", "--force"]]) == 0
    (line,) = _assumed(capsys.readouterr().err)
    assert f"assumed {run_dir} is that run and left {tmp_path / 'models/dqn-copy/run-0'} out" in line
    rows = read_results(ResultsStore(str(tmp_path / "B")))
    played = [(a, r, s) for a, r, s in zip(*(rows[c].to_pylist() for c in ("agent", "run", "seed")), strict=True)]
    assert sorted(row for row in played if row[0] == "dqn") == [("dqn", 0, 1), ("dqn", 0, 2)]


def test_an_artifact_that_is_a_fifo_is_refused_by_the_benchmark_not_waited_on(tmp_path):
    run_dir = tmp_path / "dqn"
    run_dir.mkdir()
    os.mkfifo(run_dir / SB3_MODEL_FILE)
    with pytest.raises(ForeignFileError, match="not a regular file"):
        AgentSpec("dqn", str(run_dir), 0).fingerprint(GAConfig(), 0)


def test_a_network_of_impossible_widths_in_agent_json_is_named_there(tmp_path):
    run_dir = tmp_path / "ppo"
    run_dir.mkdir()
    meta = {"backend": "jax", "network": "actor_critic", "pi_arch": [-5, "x"], "vf_arch": [32, 32]}
    write_agent_metadata(run_dir, "ppo", envs.SortingPlantEnv(), "jax_params.npz", PlantParams(), meta)
    (run_dir / "jax_params.npz").write_bytes(b"")
    with pytest.raises(AgentLoadError, match=r"agent.json: pi_arch is \[-5, 'x'\], not a list of at most"):
        load_agent(run_dir)


def test_a_finished_run_whose_config_holds_a_yaml_tag_is_one_line_naming_it(tmp_path):
    from orchestrator.errors import UserError
    from orchestrator.run_dir import RunDir

    run = RunDir.named(tmp_path / "models").run("dqn", 0)
    run.here.mkdir(parents=True)
    (run.here / "metrics.json").write_text("{}")
    (run.here / "config.yaml").write_text('x: !!python/object/apply:os.system ["true"]\n')
    with pytest.raises(UserError, match="config.yaml: not the plain YAML mapping evodemo writes"):
        run.decided_by()


# Loading runs no code.


def _sb3_run(root: Path, folder: str = "dqn") -> Path:
    """A run directory `root/folder` holding a real stable-baselines3 DQN model, untrained."""
    import stable_baselines3

    run_dir = root / folder
    run_dir.mkdir(parents=True)
    model = stable_baselines3.DQN("MlpPolicy", envs.SortingPlantEnv(), buffer_size=100, device="cpu")
    model.save(run_dir / SB3_MODEL_FILE)
    write_agent_metadata(run_dir, "dqn", envs.SortingPlantEnv(), SB3_MODEL_FILE, PlantParams(), {"algorithm": "DQN"})
    return run_dir


class _Marker:
    def __init__(self, path: Path) -> None:
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def _rewrite_data(model: Path, change) -> None:
    with zipfile.ZipFile(model) as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    data = json.loads(entries["data"])
    change(data)
    entries["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(model, "w") as archive:
        for name, value in entries.items():
            archive.writestr(name, value)


def _serialised(value) -> dict:
    return {":type:": "<class 'x'>", ":serialized:": base64.b64encode(cloudpickle.dumps(value)).decode()}


def test_a_model_whose_data_holds_code_in_a_value_evodemo_writes_loads_without_running_it(tmp_path):
    run_dir = _sb3_run(tmp_path)
    marker = tmp_path / "ran"
    _rewrite_data(run_dir / SB3_MODEL_FILE, lambda data: data.update(exploration_schedule=_serialised(_Marker(marker))))
    agent = load_agent(run_dir)
    observation, _ = envs.SortingPlantEnv().reset(seed=0)
    agent.predict(observation)
    assert not marker.exists()


def test_a_model_whose_data_holds_a_value_evodemo_never_writes_is_refused_without_running_it(tmp_path):
    run_dir = _sb3_run(tmp_path)
    marker = tmp_path / "ran"
    _rewrite_data(run_dir / SB3_MODEL_FILE, lambda data: data.update(surprise=_serialised(_Marker(marker))))
    with pytest.raises(AgentLoadError, match="serialised values evodemo does not write \\(surprise\\)"):
        load_agent(run_dir)
    assert not marker.exists()


def test_a_model_whose_weights_are_a_pickle_is_refused_without_running_it(tmp_path):
    run_dir = _sb3_run(tmp_path)
    marker = tmp_path / "ran"
    with zipfile.ZipFile(run_dir / SB3_MODEL_FILE) as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    path = tmp_path / "policy.pth"
    torch.save({"weight": _Marker(marker)}, path)
    entries["policy.pth"] = path.read_bytes()
    with zipfile.ZipFile(run_dir / SB3_MODEL_FILE, "w") as archive:
        for name, value in entries.items():
            archive.writestr(name, value)
    with pytest.raises(AgentLoadError, match="damaged, or not a model written by evodemo"):
        load_agent(run_dir)
    assert not marker.exists()


def test_the_reliability_page_states_the_number_of_damaged_folder_cases():
    text = " ".join((REPO / "docs" / "reliability.md").read_text().split())
    assert f"{len(DAMAGED_FOLDERS)} damaged records of a results folder" in text


def test_a_run_record_with_its_seeds_written_as_lists_reports_and_compares_as_the_shipped_one(folder, tmp_path):
    """A metrics.json whose seeds are lists of numbers (as another tool might write them)
    instead of range strings: the report and compare read it as the same run."""
    record = folder / RUN / "metrics.json"
    metrics = json.loads(record.read_text())
    metrics["seeds"] = {"train": list(range(20000, 20200)), "eval": list(range(30000, 30005))}
    record.write_text(json.dumps(metrics))
    assert main(["compare", str(QUICK), str(folder), "--agents", "dqn", "--json", str(tmp_path / "c.json")]) == 0
    (row,) = json.loads((tmp_path / "c.json").read_text())["agents"]
    assert row["mean_a"] == row["mean_b"] and row["runs_a"] == row["runs_b"] == 3
    shipped = shutil.copytree(QUICK, tmp_path / "shipped")
    assert main(["report", str(folder)]) == 0 and main(["report", str(shipped)]) == 0
    body = (shipped / "report.md").read_text().split("\n## ", 1)[1]
    assert (folder / "report.md").read_text().split("\n## ", 1)[1] == body

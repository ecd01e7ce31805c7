"""A study's videos: which run each cell and kind shows, and what the manifest records."""

import json
import shutil
from pathlib import Path

import imageio.v2 as imageio
import pytest

from intersection_adapt.config import as_dict, load_scenario
from intersection_adapt.errors import UsageError
from intersection_adapt.records.summaries import VIDEO_MANIFEST, file_sha256
from intersection_adapt.seeds import eval_seeds
from intersection_adapt.studies.videos import choose, prepare_rerun, record_study, study_videos

REPO = Path(__file__).resolve().parents[2]
MODEL = REPO / "checkpoints" / "dqn-gap80.zip"  # the reproduction's shipped DQN base


def _run(
    root: Path,
    name: str,
    accuracy: float,
    kind: str = "dqn",
    regime: str = "policy+expert",
    source: float = 80.0,
    model: bool = False,
    **fields,
) -> Path:
    """A finished adaptation folder: its record (the gap80 scenario at 80 px) and, with
    ``model``, the shipped DQN as its model."""
    folder = root / name
    folder.mkdir(parents=True)
    settings = as_dict(load_scenario("gap80"))
    record = {
        "settings": settings,
        "gap_px": 80.0,
        "regime": regime,
        "seed": 0,
        "base": kind,
        "transfer": {"source_gap_px": source, "final_accuracy": accuracy},
        "commit": "c" * 40,
        "curve": [[0, 0.5]],
    } | fields
    (folder / "summary.json").write_text(json.dumps(record))
    if model:
        shutil.copyfile(MODEL, folder / "model.zip")
    return folder


def test_each_cell_and_kind_shows_its_run_of_median_final_accuracy(tmp_path: Path) -> None:
    """Four dqn runs (0.1, 0.5, 0.3, 0.9): the lower median, 0.3, is 2 of 4; one bc run is its
    own median; another source rule is another cell; another regime is left out."""
    for i, acc in enumerate((0.1, 0.5, 0.3, 0.9)):
        _run(tmp_path, f"dqn/seed{i}", acc)
    _run(tmp_path, "bc/seed0", 0.7, kind="bc")
    _run(tmp_path, "from160/seed0", 0.2, source=160.0)
    _run(tmp_path, "policy/seed0", 0.99, regime="policy")
    got = {(c.source_px, c.kind): c for c in choose(tmp_path, "policy+expert")}
    assert set(got) == {(80.0, "bc"), (80.0, "dqn"), (160.0, "dqn")}
    dqn = got[(80.0, "dqn")]
    assert (dqn.run, dqn.final_accuracy, dqn.rank, dqn.runs) == (tmp_path / "dqn/seed2", 0.3, 2, 4)
    assert dqn.stem == "oracle/80-80/dqn"
    assert (got[(80.0, "bc")].rank, got[(80.0, "bc")].runs) == (1, 1)
    assert [c.kind for c in choose(tmp_path, "policy")] == ["dqn"]
    with pytest.raises(UsageError, match="no finished random\\+expert adaptation"):
        choose(tmp_path, "random+expert")
    with pytest.raises(UsageError, match="is not a folder"):
        choose(tmp_path / "dqn/seed0/summary.json", "policy+expert")


def test_the_video_shows_the_chosen_run_and_the_manifest_names_it(tmp_path: Path) -> None:
    """The chosen run's model plays the first episode of the final evaluation's block on the
    scene of its own record; the manifest names the run (relative to the study), the model's
    hash and the episode; a second recording refuses and leaves the first as it was."""
    study, out = tmp_path / "study", tmp_path / "videos"
    _run(study, "dqn/seed0", 0.2, model=True)
    chosen = _run(study, "dqn/seed1", 0.6, model=True)
    _run(study, "dqn/seed2", 0.9, model=True)
    _run(study, "bc/seed0", 0.5, kind="bc")  # its model was not kept: listed, not filmed
    (entry,) = record_study(study, out, "policy+expert", "python -m test")
    manifest = json.loads((out / VIDEO_MANIFEST).read_text())
    assert manifest["videos"] == [entry] and manifest["command"] == "python -m test"
    (gone,) = manifest["missing"]
    assert (gone["kind"], gone["run"], gone["rank"]) == ("bc", "bc/seed0", 1)
    assert "model.zip was not kept" in gone["reason"] and not (out / "oracle/80-80/bc.mp4").exists()
    assert entry["run"] == "dqn/seed1" and entry["model_sha256"] == file_sha256(MODEL)
    assert (entry["rank"], entry["runs"], entry["final_accuracy"]) == (2, 3, 0.6)
    scenario = load_scenario("gap80")
    assert entry["seed"] == eval_seeds(scenario.evaluation.seed_offset, 0, 1)[0]
    assert entry["video"] == "oracle/80-80/dqn.mp4" and entry["still"] == "oracle/80-80/dqn.png"
    frames = sum(1 for _ in imageio.get_reader(str(out / entry["video"])))
    assert frames == entry["frames"] > 1 and entry["outcome"] == "safe"
    assert (out / entry["still"]).is_file() and (chosen / "model.zip").is_file()
    before = (out / VIDEO_MANIFEST).read_bytes()
    with pytest.raises(UsageError, match="exists: remove it to record again"):
        record_study(study, out, "policy+expert", "python -m test")
    assert (out / VIDEO_MANIFEST).read_bytes() == before


def test_a_study_without_any_chosen_model_is_refused_before_anything_is_written(
    tmp_path: Path,
) -> None:
    """A copy of a study's records (no models) cannot be filmed: one clear error, no folder."""
    _run(tmp_path / "study", "dqn/seed0", 0.5)
    with pytest.raises(UsageError, match=r"dqn/seed0 has no model\.zip"):
        record_study(tmp_path / "study", tmp_path / "videos", "policy+expert", "x")
    assert not (tmp_path / "videos").exists()


def test_a_chosen_run_without_its_model_is_filmed_from_its_rerun_of_the_same_task(
    tmp_path: Path,
) -> None:
    """The study kept no models; the rerun folder (same layout) holds the chosen runs' reruns.
    dqn's rerun has the study's curve (bit for bit), bc's another (a host's rounding): both are
    filmed from their reruns and the manifest says which. A rerun of another seed or commit is
    refused before anything is written; a chosen run with no rerun stays missing."""
    study, rerun, out = tmp_path / "study", tmp_path / "rerun", tmp_path / "videos"
    _run(study, "dqn/seed0", 0.4)
    _run(study, "bc/seed0", 0.5, kind="bc")
    _run(study, "from160/seed0", 0.2, source=160.0)
    _run(rerun, "dqn/seed0", 0.4, model=True)
    _run(rerun, "bc/seed0", 0.6, kind="bc", model=True, curve=[[0, 0.6]])
    entries = {e["kind"]: e for e in record_study(study, out, "policy+expert", "x", rerun)}
    dqn, bc = entries["dqn"], entries["bc"]
    assert (dqn["model_from"], dqn["rerun_identical"], dqn["run"]) == ("rerun", True, "dqn/seed0")
    assert dqn["rerun_members"] == 1  # a record without an ensemble ran alone
    assert (bc["rerun_identical"], bc["rerun_final_accuracy"], bc["final_accuracy"]) == (
        False,
        0.6,
        0.5,
    )
    assert dqn["rerun"].endswith("rerun/dqn/seed0") and dqn["model_sha256"] == file_sha256(MODEL)
    manifest = json.loads((out / VIDEO_MANIFEST).read_text())
    assert [(m["source_px"], m["kind"]) for m in manifest["missing"]] == [(160.0, "dqn")]
    assert manifest["settings"]["rerun"].endswith("rerun")
    for field, value in (("seed", 1), ("commit", "d" * 40)):
        other = tmp_path / f"other-{field}"
        _run(other, "dqn/seed0", 0.4, model=True, **{field: value})
        with pytest.raises(UsageError, match=f"is not a rerun of .*: its {field} differs"):
            record_study(study, tmp_path / field, "policy+expert", "x", other)
        assert not (tmp_path / field).exists()
    with pytest.raises(UsageError, match=r"--rerun .* is not a folder"):
        record_study(study, tmp_path / "v2", "policy+expert", "x", tmp_path / "nowhere")


def test_a_rerun_folder_holds_every_record_but_those_of_the_chosen_runs_without_a_model(
    tmp_path: Path,
) -> None:
    """Three dqn runs without models (the median, seed1, is chosen) and a bc run with its own:
    the folder gets the records of dqn seeds 0 and 2 and of bc, byte for byte, and none for
    seed1, so the study's command reruns seed1 alone. A second preparation is refused, as is
    a study whose chosen runs all kept their models."""
    study, rerun = tmp_path / "study", tmp_path / "rerun"
    for i, acc in enumerate((0.2, 0.6, 0.9)):
        _run(study, f"dqn/seed{i}", acc)
    _run(study, "bc/seed0", 0.5, kind="bc", model=True)
    lines = study_videos(study, Path("unused"), None, rerun, "policy+expert", "x")
    assert lines == ["to rerun: dqn/seed1 (oracle/80-80/dqn)"]  # what record --study prints
    copied = sorted(p.relative_to(rerun).as_posix() for p in rerun.rglob("*") if p.is_file())
    assert copied == ["bc/seed0/summary.json", "dqn/seed0/summary.json", "dqn/seed2/summary.json"]
    assert (rerun / "dqn/seed2/summary.json").read_bytes() == (
        study / "dqn/seed2/summary.json"
    ).read_bytes()
    with pytest.raises(UsageError, match="exists: a rerun needs a fresh folder"):
        prepare_rerun(study, "policy+expert", rerun)
    kept = tmp_path / "kept"
    _run(kept, "bc/seed0", 0.5, kind="bc", model=True)
    with pytest.raises(UsageError, match=r"every chosen run under .* kept its model"):
        prepare_rerun(kept, "policy+expert", tmp_path / "other")
    assert not (tmp_path / "other").exists()

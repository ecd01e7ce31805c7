"""Typed run records: what an adaptation's or a base's ``summary.json`` holds, with its schema.

``RunSummary`` (with its ``TransferMetrics``) and ``BaseRecord`` are written with ``to_json``
and read with ``from_json``; the file carries ``schema`` (``SCHEMA``). A record written before
the schema (no ``schema`` key: version 1) is migrated on read: its base checkpoint, which the
study's temporary clones named by an absolute path, is named relative to the repository root.
Records name files relative to the repository root (``relative_path``), never by a machine's
path. A base checkpoint is identified by the sha256 of its weights (schema 3:
``agents.checkpoints.checkpoint_weights_sha256``, the same for the same tensors whatever zip
holds them); records of schema 2 hold the sha256 of the zip's bytes (``file_sha256``).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from intersection_adapt.atomic import write_atomic
from intersection_adapt.provenance import ROOT
from intersection_adapt.vocab import BaseKind

SCHEMA = 3
#: The folders of the repository that records point into (a path is cut back to the first).
ANCHORS = ("checkpoints", "results", "runs")
#: a study's folder of its distinct resolved scenarios, each ``SHA.json`` (``pack``)
SCENARIOS = "scenarios"
#: a study's videos' manifest (``studies/videos.py`` writes it, the report reads it)
VIDEO_MANIFEST = "videos.json"


def relative_path(path: str | Path | None) -> str | None:
    """``path`` relative to the repository root when it lies inside it; a path recorded in
    another checkout (a study's temporary clone) is cut back to its first ``ANCHORS`` folder;
    anything else is kept as given. None stays None."""
    if path is None:
        return None
    p = Path(path)
    if not p.is_absolute():
        return p.as_posix()
    try:
        return p.resolve().relative_to(ROOT).as_posix()
    except ValueError:
        parts = p.parts
        for i, part in enumerate(parts):
            if part in ANCHORS:
                return Path(*parts[i:]).as_posix()
        return p.as_posix()


def scenario_sha256(settings: dict[str, Any]) -> str:
    """The sha256 (hex) of a resolved scenario, over its canonical JSON (sorted keys)."""
    text = json.dumps(settings, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def _packed(settings: Any) -> bool:
    return isinstance(settings, dict) and set(settings) == {"sha256"}


def _stored_scenario(path: Path, sha: str) -> dict[str, Any]:
    """The resolved scenario ``sha`` from ``SCENARIOS/sha.json`` of the nearest folder above
    ``path`` that holds it, checked against its name (once per file and process: it is named
    by its content and unchanged)."""
    for parent in Path(path).resolve().parents:
        stored = parent / SCENARIOS / f"{sha}.json"
        if stored.is_file():
            st = stored.stat()  # a changed file is read and checked again
            return json.loads(_verified_text(str(stored), sha, st.st_mtime_ns, st.st_size))
    raise ValueError(f"{relative_path(path)}: its scenario {sha[:12]} is stored in no folder above")


@functools.lru_cache(maxsize=1024)
def _verified_text(stored: str, sha: str, mtime_ns: int, size: int) -> str:
    text = Path(stored).read_text()
    if scenario_sha256(json.loads(text)) != sha:
        raise ValueError(f"{relative_path(stored)} is not the scenario its name says")
    return text


def read_record(path: str | Path) -> dict[str, Any]:
    """A run record's JSON with its ``settings`` resolved. A packed record (``pack``) names
    its resolved scenario by sha256, ``{"sha256": H}``, stored once per study in
    ``SCENARIOS/H.json``; an unpacked one holds it whole. Either loads the same.

    Raises:
        OSError, ValueError: no readable record, or its scenario is missing or altered.
    """
    path = Path(path)
    data = json.loads(path.read_text())
    if isinstance(data, dict) and _packed(data.get("settings")):
        data["settings"] = _stored_scenario(path, data["settings"]["sha256"])
    return data


def pack(root: str | Path) -> tuple[int, int, int]:
    """Store each distinct resolved scenario of the records under ``root`` once, in
    ``root/SCENARIOS/SHA.json``, and have the records reference it; remove each run's
    ``scenario.json`` that repeats its record's settings. Settings that are not a scenario (a
    task's few fields) stay inline. Nothing a reader sees changes (``read_record``).

    Returns:
        (records packed, scenarios stored, ``scenario.json`` files removed).
    """
    root = Path(root)
    packed, stored, removed = 0, set(), 0
    for summary in sorted(root.rglob("summary.json")):
        data = json.loads(summary.read_text())
        settings = data.get("settings") if isinstance(data, dict) else None
        if not isinstance(settings, dict) or "rule" not in settings:
            continue
        sha = scenario_sha256(settings)
        target = root / SCENARIOS / f"{sha}.json"
        if sha not in stored and not target.is_file():
            target.parent.mkdir(exist_ok=True)
            write_atomic(target, json.dumps(settings, indent=2, default=str) + "\n")
        stored.add(sha)
        write_atomic(summary, json.dumps(data | {"settings": {"sha256": sha}}, indent=2) + "\n")
        packed += 1
        twin = summary.with_name("scenario.json")
        if twin.is_file() and json.loads(twin.read_text()) == settings:
            twin.unlink()
            removed += 1
    return packed, len(stored), removed


def file_sha256(path: str | Path | None) -> str | None:
    """The sha256 of a file's bytes (hex), or None for no file."""
    if path is None:
        return None
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


@dataclass(frozen=True)
class RunKey:
    """Which cell of a study an adaptation record belongs to, read from the record itself."""

    flags: str
    gap_px: float
    regime: str
    seed: int
    base: BaseKind

    @classmethod
    def of(cls, data: dict[str, Any]) -> RunKey:
        """The key of an adaptation record (its JSON, any schema).

        Raises:
            KeyError: not an adaptation record.
        """
        data = migrate(data)
        flags = data["settings"]["observation"]["flags"]
        return cls(
            flags, float(data["gap_px"]), data["regime"], int(data["seed"]), BaseKind(data["base"])
        )


@dataclass(frozen=True)
class TransferMetrics:
    """``summary.json["transfer"]`` of an adaptation (formulas: ``run/transfer.py``).

    Accuracies are fractions of evaluation episodes; steps are env steps (None: never).
    """

    criterion: str
    initial_accuracy: float
    scratch_initial_accuracy: float
    jumpstart: float
    steps_to_reach: int | None
    steps_to_settle: int | None
    auc: float
    final_accuracy: float
    final_accuracy_ci: list[float]
    final_episodes: int
    scratch_auc: float | None
    transfer_ratio: float | None
    base_env_steps: int | None
    adapt_env_steps: int
    total_env_steps: int | None
    training_outcomes: dict[str, int]
    training_outcomes_by_behaviour: dict[str, dict[str, int]]
    source_gap_px: float
    source_accuracy_before: float | None
    source_accuracy_after: float
    forgetting: float | None
    # the final evaluation's over-caution (issue 21; absent from older records): acceptable
    # gaps let pass per episode, frozen share, median delay behind the rule's expert [s]
    rejected_gaps_mean: float | None = None
    frozen_share: float | None = None
    median_delay_s: float | None = None

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> TransferMetrics:
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})


@dataclass(frozen=True)
class Header:
    """What every run record starts with (``provenance.run_record``): the command as typed,
    the resolved settings, the package versions and the commit."""

    command: str
    settings: dict[str, Any]
    versions: dict[str, str]
    commit: str
    dirty: bool


@dataclass(frozen=True)
class RunSummary(Header):
    """An adaptation run's ``summary.json``: its header (command, settings, versions,
    provenance) and what it measured.

    Attributes:
        base: the kind of base retrained.
        base_checkpoint: its zip, relative to the repository root (None: scratch).
        base_sha256: the sha256 of its weights (schema 3; schema 2: of the zip's bytes; None:
            scratch, or a record older than schema 2).
        gap_px: the target rule [px].
        regime, seed: the retraining regime and the run seed.
        env_steps, episodes: env steps and episodes of retraining.
        curve: what the accuracy curve says (``records/curves.summarise``).
        final_evaluation: the final evaluation of the adapted model.
        transfer: the transfer metrics.
        ensemble: for a member of an ensemble (``agents/ensemble.py``): ``members``, its
            ``index`` and every member's ``seeds``; None for a single run.
    """

    base: BaseKind
    base_checkpoint: str | None
    gap_px: float
    regime: str
    seed: int
    env_steps: int
    episodes: int
    wall_s: float
    steps_per_s: float | None
    resumed: bool
    curve: dict[str, Any]
    final_evaluation: dict[str, Any]
    transfer: TransferMetrics
    videos: list[Any] = field(default_factory=list)
    base_sha256: str | None = None
    ensemble: dict[str, Any] | None = None
    schema: int = SCHEMA

    @property
    def flags(self) -> str:
        """The observation mode the run saw (from its resolved settings)."""
        return self.settings["observation"]["flags"]

    def to_json(self) -> str:
        data = dataclasses.asdict(self)
        data["transfer"] = self.transfer.to_json()
        return json.dumps(data, indent=2, default=str) + "\n"

    @classmethod
    def from_json(cls, text: str) -> RunSummary:
        """A record from its JSON text, migrated from an older schema.

        Raises:
            ValueError: not JSON, a newer schema than this code knows, or a missing field.
        """
        data = migrate(json.loads(text))
        names = {f.name for f in dataclasses.fields(cls)}
        missing = names - set(data) - {"videos", "base_sha256", "ensemble", "schema"}
        if missing:
            raise ValueError(f"not an adaptation record: no {', '.join(sorted(missing))}")
        kwargs = {k: v for k, v in data.items() if k in names}
        kwargs["base"] = BaseKind(kwargs["base"])
        kwargs["transfer"] = TransferMetrics.from_json(kwargs["transfer"])
        return cls(**kwargs)

    @classmethod
    def load(cls, path: Path) -> RunSummary:
        """The record at ``path``, packed or not (``read_record``)."""
        return cls.from_json(json.dumps(read_record(path)))


@dataclass(frozen=True)
class BaseRecord(Header):
    """A trained base's ``summary.json`` (and the ``.json`` shipped beside its zip).

    Attributes:
        base: ``dqn`` or ``bc``.
        gap_px: the rule it was trained on [px].
        env_steps: a DQN's training env steps (None for BC).
        episodes: training episodes (BC: its roll-outs).
        labelled_states: a BC base's labelled states (None for a DQN).
        final_evaluation, curve: as for an adaptation.
        shipped_to: the checkpoint it was copied to, relative to the repository root.
        ensemble: as for an adaptation (None: trained alone).
        selected_steps: a DQN's curve point whose networks the base has (the last one, or the
            best with ``[train] keep_best``; None: a BC base, or a record from before it).
        weights_sha256: the sha256 of its Q-network's weights, the ``base_sha256`` of the
            runs retrained from it (None: a record older than schema 3).
    """

    base: BaseKind
    gap_px: float
    seed: int
    env_steps: int | None
    episodes: int
    labelled_states: int | None
    wall_s: float
    steps_per_s: float | None
    final_evaluation: dict[str, Any]
    curve: dict[str, Any]
    shipped_to: str | None = None
    ensemble: dict[str, Any] | None = None
    selected_steps: int | None = None
    weights_sha256: str | None = None
    schema: int = SCHEMA

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=2, default=str) + "\n"

    @classmethod
    def from_json(cls, text: str) -> BaseRecord:
        """A base record from its JSON text (schema 1 migrated: ``shipped_to`` made relative).

        Raises:
            ValueError: not JSON, a newer schema, or not a base record.
        """
        data = migrate(json.loads(text))
        data["shipped_to"] = relative_path(data.get("shipped_to"))
        names = {f.name for f in dataclasses.fields(cls)}
        optional = {"shipped_to", "ensemble", "selected_steps", "weights_sha256", "schema"}
        missing = names - set(data) - optional
        if missing:
            raise ValueError(f"not a base record: no {', '.join(sorted(missing))}")
        kwargs = {k: v for k, v in data.items() if k in names}
        kwargs["base"] = BaseKind(kwargs["base"])
        return cls(**kwargs)

    @classmethod
    def load(cls, path: Path) -> BaseRecord:
        """The base record at ``path``, packed or not (``read_record``)."""
        return cls.from_json(json.dumps(read_record(path)))


def migrate(data: dict[str, Any]) -> dict[str, Any]:
    """A record of any schema as the current one (a new dict).

    Schema 1 (no ``schema`` key): ``base_checkpoint`` named by an absolute path, no
    ``base_sha256``; an old ``commit`` of ``SHA-dirty`` keeps its meaning in ``dirty``.
    Schema 2: ``base_sha256`` is the zip's; it is kept as it is (a reader matching bases
    accepts either hash), and the record keeps its ``schema``.

    Raises:
        ValueError: a schema newer than ``SCHEMA``.
    """
    out = dict(data)
    version = int(out.get("schema", 1))
    if version > SCHEMA:
        raise ValueError(f"record schema {version} is newer than this code's ({SCHEMA})")
    if version < 2:
        if "base_checkpoint" in out:
            out["base_checkpoint"] = relative_path(out["base_checkpoint"])
            out.setdefault("base_sha256", None)
        commit = str(out.get("commit") or "unknown")
        out["commit"] = commit.removesuffix("-dirty")
        out["dirty"] = bool(out.get("dirty")) or commit.endswith("-dirty")
        out["schema"] = SCHEMA
    return out

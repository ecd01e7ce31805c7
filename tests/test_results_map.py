"""``results/README.md`` maps every folder of ``results/`` and ``checkpoints/``: a folder added
without a row fails here."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_every_results_and_checkpoints_folder_is_mapped() -> None:
    text = (ROOT / "results" / "README.md").read_text()
    missing = [
        f"{top}/{d.name}"
        for top in ("results", "checkpoints")
        for d in sorted((ROOT / top).iterdir())
        if d.is_dir() and f"| `{d.name}" not in text
    ]
    assert not missing, f"add a row to results/README.md for {missing}"


def test_the_map_names_no_folder_that_does_not_exist() -> None:
    import re

    text = (ROOT / "results" / "README.md").read_text()
    for section, top in (("## `results/`", "results"), ("## `checkpoints/`", "checkpoints")):
        body = text.split(section, 1)[1].split("\n## ", 1)[0]
        for name in re.findall(r"^\| `([^`]+)/?`", body, flags=re.MULTILINE):
            assert (ROOT / top / name.rstrip("/")).exists(), f"{top}/{name} does not exist"

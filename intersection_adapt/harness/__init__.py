"""Running things: base training, adaptation, evaluation, recording, benchmarks, run folders and
resumable snapshots. Library functions that take dataclasses and return results; they never
parse argv and never print (the commands in ``intersection_adapt/*.py`` do)."""

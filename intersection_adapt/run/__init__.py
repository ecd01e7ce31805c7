"""One run: base training, adaptation, evaluation, runs trained together as an ensemble,
resumable snapshots, the training envs, transfer metrics, the run folder and the episode
recorder. Library functions that take dataclasses and return results; they never parse argv
and never print (the commands in ``intersection_adapt/*.py`` do)."""

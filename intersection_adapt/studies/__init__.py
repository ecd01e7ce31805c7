"""The study: many runs as tasks, planned by design and run on a local pool or on Ray.

``plan.py`` turns a ``StudyRun`` into phases of tasks, ``tasks.py`` holds one dataclass per
task kind (each knows how to run itself), ``executors.py`` runs them.
"""

from intersection_adapt.studies.executors import (
    RAY_TASK_RETRIES,
    check_provenance,
    execute,
    run_study,
    run_task,
)
from intersection_adapt.studies.plan import plan, transfer_label
from intersection_adapt.studies.study_run import DEFAULT_SCENARIOS, Design, Executor, StudyRun
from intersection_adapt.studies.tasks import TASKS, Task, TaskKind
from intersection_adapt.studies.validation import validate

__all__ = [
    "DEFAULT_SCENARIOS",
    "RAY_TASK_RETRIES",
    "TASKS",
    "Design",
    "Executor",
    "StudyRun",
    "Task",
    "TaskKind",
    "check_provenance",
    "execute",
    "plan",
    "run_study",
    "run_task",
    "transfer_label",
    "validate",
]

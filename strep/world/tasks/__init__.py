"""The six tasks of the paper (Sec. IV.A) as synthetic-world task definitions."""

from strep.world.tasks.articulated import DrawerMatching, MicrowaveOpening
from strep.world.tasks.base import Demo, GraspSpec, Layout, Task
from strep.world.tasks.tabletop import ApplePlacement, BarTapping, BottlePlacement, TableWiping

#: Task name -> definition, in the paper's order.
TASK_DEFS: dict[str, Task] = {
    t.name: t
    for t in (
        ApplePlacement(),
        BottlePlacement(),
        BarTapping(),
        DrawerMatching(),
        MicrowaveOpening(),
        TableWiping(),
    )
}

__all__ = ["TASK_DEFS", "Demo", "GraspSpec", "Layout", "Task"]

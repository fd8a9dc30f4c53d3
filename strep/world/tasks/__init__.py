"""The six tasks of the paper (Sec. IV.A) as synthetic-world task definitions."""

from strep.world.tasks.articulated import DrawerMatching, MicrowaveOpening
from strep.world.tasks.base import Demo, GraspSpec, Layout, Task
from strep.world.tasks.tabletop import ApplePlacement, BarTapping, BottlePlacement, TableWiping
from strep.world.tasks.wider import BlockOnStand, BoardWiping, BoxStacking, LidOpening, TinOnRamp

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

#: Tasks unlike the paper's six (one or more per geometry), same task classes and code paths.
NEW_TASK_DEFS: dict[str, Task] = {
    t.name: t for t in (BlockOnStand(), TinOnRamp(), LidOpening(), BoardWiping(), BoxStacking())
}

#: Every task the world can generate: the paper's six, then the new ones.
ALL_TASK_DEFS: dict[str, Task] = {**TASK_DEFS, **NEW_TASK_DEFS}

__all__ = ["ALL_TASK_DEFS", "NEW_TASK_DEFS", "TASK_DEFS", "Demo", "GraspSpec", "Layout", "Task"]

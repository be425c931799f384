"""Which trajectories a command trains or evaluates on: a data spec (a trajectory file, or `human:train` /
`human:test` for the 2019 trials) narrowed to one layout and one meta split. Trajectories of held-out members
(split "heldout") are evaluation data: they are left out unless that split is asked for by name."""

from __future__ import annotations

from gamma_coop.data import human
from gamma_coop.data.store import Trajectory, TrajectoryFileError, load_trajectories


class DataSelectionError(ValueError):
    """A data spec that names nothing usable; the message says why."""


def select_trajectories(spec: str, layout: str | None = None,
                        split: str | None = None) -> tuple[list[Trajectory], str]:
    """(trajectories of one layout, a description of them) from a data spec."""
    try:
        if spec.startswith("human:"):
            part = spec.partition(":")[2]
            if part not in human.SPLITS:
                raise DataSelectionError(f"{spec}: the human data has splits {', '.join(human.SPLITS)}")
            trajectories = human.human_trajectories(part, layout)
        else:
            trajectories = load_trajectories(spec)
    except (FileNotFoundError, TrajectoryFileError, human.HumanDataError) as err:
        raise DataSelectionError(str(err)) from None
    if layout is not None:
        trajectories = [t for t in trajectories if t.layout == layout or t.meta.get("data_layout") == layout]
    if split is not None:
        trajectories = [t for t in trajectories if t.meta.get("split") == split]
    else:
        trajectories = [t for t in trajectories if t.meta.get("split") != "heldout"]
    if not trajectories:
        raise DataSelectionError(f"{spec}: no trajectories" + (f" of layout {layout}" if layout else "")
                                 + (f" in split {split!r}" if split else ""))
    layouts_found = sorted({t.layout for t in trajectories})
    if len(layouts_found) > 1:
        raise DataSelectionError(f"{spec} holds several layouts ({', '.join(layouts_found)}); pick one with --layout")
    return trajectories, spec + (f" (split {split})" if split else "")

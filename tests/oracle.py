"""overcooked-ai 1.1.0 as a test oracle, with the old dynamics of its later master reproduced here.

overcooked_ai 1.1.0 uses `np.Inf`, which numpy 2 removed: the alias is restored before importing it.
"""

from __future__ import annotations

import numpy as np

if not hasattr(np, "Inf"):
    np.Inf = np.inf

import warnings  # noqa: E402

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from overcooked_ai_py.mdp import overcooked_mdp as oai_mdp  # noqa: E402
    from overcooked_ai_py.planning.planners import MotionPlanner  # noqa: E402

from gamma_coop.overcooked import Overcooked  # noqa: E402

OvercookedState = oai_mdp.OvercookedState


class OldDynamicsGridworld(oai_mdp.OvercookedGridworld):
    """overcooked_ai's later `old_dynamics=True`: an empty-handed interact never starts a pot; an idle pot
    with 3 ingredients starts by itself at the start of the environment effects and ticks in the same step."""

    def soup_to_be_cooked_at_location(self, state, pos):
        return False

    def step_environment_effects(self, state):
        state.timestep += 1
        for obj in state.objects.values():
            if obj.name == "soup":
                if not obj.is_cooking and not obj.is_ready and len(obj.ingredients) == 3:
                    obj.begin_cooking()
                if obj.is_cooking:
                    obj.cook()


class _PlannerOnly:
    """featurize_state only reads `mlam.motion_planner`; NO_COUNTERS_PARAMS means no counter goals."""

    def __init__(self, mdp):
        self.motion_planner = MotionPlanner(mdp, counter_goals=[])


def oracle_mdp(env: Overcooked):
    """The overcooked_ai gridworld of `env`'s layout (configuring overcooked_ai's global Recipe class)."""
    params = dict(env.layout.spec)
    grid = [row.strip() for row in params.pop("grid").strip("\n").split("\n")]
    params.pop("dynamics", None)  # ours: which cooking rule the file plays (overcooked-ai has one)
    if "start_state" in params:
        params["start_state"] = OvercookedState.from_dict(params["start_state"])
    params["layout_name"] = env.layout.name
    mdp = oai_mdp.OvercookedGridworld.from_grid(grid, params)
    if env.dynamics == "old":
        mdp.__class__ = OldDynamicsGridworld
    return mdp


def oracle_planner(mdp):
    return _PlannerOnly(mdp)


def to_oracle_state(env: Overcooked, state) -> OvercookedState:
    # deepcopy drops the cook_time that from_dict keeps from the dict (-1 for idle soups in 1.1.0's format)
    return OvercookedState.from_dict(env.to_oai_dict(state)).deepcopy()


def canonical(d: dict) -> tuple:
    """Hashable summary of a 1.1.0 state dict; ingredients as counts (their order never matters)."""
    def obj(o):
        if o is None:
            return None
        if o["name"] != "soup":
            return (o["name"], tuple(o["position"]))
        names = [i["name"] for i in o["_ingredients"]]
        return ("soup", tuple(o["position"]), names.count("onion"), names.count("tomato"), o["cooking_tick"])
    players = tuple((tuple(p["position"]), tuple(p["orientation"]), obj(p["held_object"])) for p in d["players"])
    objects = tuple(sorted(obj(o) for o in d["objects"]))
    orders = (tuple(tuple(o["ingredients"]) for o in d["all_orders"]),
              tuple(tuple(o["ingredients"]) for o in d["bonus_orders"]))
    return players, objects, orders, d["timestep"]

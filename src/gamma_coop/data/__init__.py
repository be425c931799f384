"""Trajectories: the on-disk store, the 2019 human data, and replay through the jitted env."""

from gamma_coop.data.store import (SCHEMA_VERSION, Trajectory, TrajectoryFileError, load_trajectories,
                                   replay_states, save_trajectories)

__all__ = ["SCHEMA_VERSION", "Trajectory", "TrajectoryFileError", "load_trajectories", "replay_states",
           "save_trajectories"]

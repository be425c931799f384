"""Fuzzing the two readers of outside files (hypothesis): the trajectory loader on random bytes, random JSON
headers and random array values, and the layout parser (with the game built from what it accepts) on random
dict literals. Every input either loads or ends in the module's own error: TrajectoryFileError, LayoutError."""

import io
import json
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gamma_coop.data import Trajectory, TrajectoryFileError, load_trajectories, save_trajectories
from gamma_coop.overcooked import Overcooked
from gamma_coop.overcooked.layouts import LayoutError, parse_layout

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
JSON = st.recursive(st.none() | st.booleans() | st.integers(-2 ** 40, 2 ** 40) | st.floats(allow_nan=False)
                    | st.text(max_size=12),
                    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=10), children,
                                                                                       max_size=4), max_leaves=12)


@pytest.fixture(scope="module")
def valid_arrays(tmp_path_factory):
    env = Overcooked("cramped_room")
    rng = np.random.default_rng(0)
    trajectories = [Trajectory("cramped_room", env.dynamics, env.initial_state(), rng.integers(0, 6, (4, 2)),
                               np.zeros(4, np.float32), {"split": "train"}) for _ in range(2)]
    path = save_trajectories(tmp_path_factory.mktemp("fuzz") / "ok.npz", trajectories)
    with np.load(path) as archive:
        return {k: archive[k] for k in archive.files}


def _load_bytes(tmp_path, data: bytes):
    path = tmp_path / "fuzz.npz"
    path.write_bytes(data)
    try:
        load_trajectories(path)
    except TrajectoryFileError:
        pass


def _npz(arrays: dict) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


@SETTINGS
@given(data=st.binary(max_size=2048))
def test_random_bytes(tmp_path, data):
    _load_bytes(tmp_path, data)


@SETTINGS
@given(data=st.binary(min_size=1, max_size=512), name=st.sampled_from(["header.npy", "actions.npy", "x.npy"]))
def test_a_zip_with_random_members(tmp_path, data, name):
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as z:
        z.writestr(name, data)
    _load_bytes(tmp_path, buffer.getvalue())


@SETTINGS
@given(header=JSON, keep=st.booleans())
def test_random_json_headers(tmp_path, valid_arrays, header, keep):
    arrays = dict(valid_arrays)
    if keep and isinstance(header, dict):  # a plausible header with random fields mixed in
        header = {**json.loads(arrays["header"].tobytes().decode()), **header}
    arrays["header"] = np.frombuffer(json.dumps(header).encode(), np.uint8)
    _load_bytes(tmp_path, _npz(arrays))


@SETTINGS
@given(field=st.sampled_from(["actions", "rewards", "lengths", "group", "row", "start0.pos", "start0.dir",
                              "start0.held", "start0.obj", "start0.soup", "start0.tick", "start0.timestep",
                              "start0.all_orders"]),
       values=st.lists(st.integers(-2 ** 31, 2 ** 31 - 1), min_size=0, max_size=40),
       dtype=st.sampled_from([np.int8, np.int32, np.int64, np.float32, np.bool_]))
def test_random_array_values(tmp_path, valid_arrays, field, values, dtype):
    arrays = dict(valid_arrays)
    original = arrays[field]
    new = np.asarray(values, np.int64).astype(dtype)
    if new.size == original.size:
        new = new.reshape(original.shape)
    arrays[field] = new
    _load_bytes(tmp_path, _npz(arrays))


SPEC_VALUES = st.one_of(JSON, st.just(float("inf")), st.integers(-10 ** 12, 10 ** 12),
                        st.just("XXPXX\nO  2O\nX1  X\nXDXSX"))
KEYS = st.sampled_from(["grid", "start_all_orders", "start_bonus_orders", "cook_time", "delivery_reward",
                        "order_bonus", "onion_time", "tomato_time", "onion_value", "tomato_value", "recipe_values",
                        "recipe_times", "rew_shaping_params", "start_state", "num_items_for_soup", "other"])


@SETTINGS
@given(spec=st.dictionaries(KEYS, SPEC_VALUES, max_size=6), grid=st.booleans())
def test_random_layout_files(spec, grid):
    if grid:
        spec = {"grid": "XXPXX\nO  2O\nX1  X\nXDXSX", **spec}
    try:
        Overcooked(parse_layout(repr(spec)), dynamics="new")
    except LayoutError:
        pass


@SETTINGS
@given(text=st.text(max_size=200))
def test_random_layout_text(text):
    try:
        parse_layout(text)
    except LayoutError:
        pass

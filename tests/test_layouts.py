import pytest

from gamma_coop.overcooked import LayoutError, Overcooked, layout_names, load_layout
from gamma_coop.overcooked.layouts import PAPER_LAYOUTS


def test_every_shipped_layout_loads():
    names = layout_names()
    assert len(names) == 46 and "multi_strategy_counter" in names  # 45 of overcooked-ai 1.1.0 + ours
    for name in names:
        layout = load_layout(name)
        if layout.num_players == 2:
            Overcooked(layout)


def test_aliases_and_paper_layouts():
    assert load_layout("random0").name == "forced_coordination"
    assert load_layout("random3").name == "counter_circuit_o_1order"
    for name in PAPER_LAYOUTS:
        assert Overcooked(name).dynamics == "old"
    assert Overcooked("counter_circuit").dynamics == "new"


def test_multi_strategy_counter():
    layout = load_layout("multi_strategy_counter")
    assert layout.grid == ("XXPPXX", "X    X", "D XX S", "X    X", "XXOTXX")
    assert layout.all_orders[3, 0] and layout.all_orders[0, 3] and layout.all_orders.sum() == 2
    assert layout.start_positions.tolist() == [[3, 3], [2, 1]]


def test_recipe_tables_follow_overcooked_ai():
    layout = load_layout("counter_circuit")  # onion 21 / tomato 13 value, 15 / 7 time
    assert layout.recipe_value[1, 2] == 21 + 26 and layout.recipe_time[2, 1] == 37
    assert layout.bonus_orders[1, 1] and layout.order_bonus == 2


def test_layout_by_path(tmp_path):
    path = tmp_path / "mine.layout"
    path.write_text('{"grid": """XXPXX\n O1 2D\n XXSXX"""}'.replace(" O1 2D", "O1 2D"))
    layout = load_layout(path)
    assert layout.name == "mine" and layout.width == 5 and Overcooked(path.__str__()).dynamics == "new"


def test_a_copy_of_a_paper_layout_keeps_its_dynamics_unless_the_file_says_otherwise(tmp_path):
    from importlib import resources
    text = (resources.files("gamma_coop.overcooked") / "layouts" / "cramped_room.layout").read_text()
    copy = tmp_path / "my_room.layout"
    copy.write_text(text)
    assert Overcooked(str(copy)).dynamics == "old"  # the grid, not the file's name, decides
    copy.write_text(text.rstrip().rstrip("}") + ', "dynamics": "new"}')
    assert Overcooked(str(copy)).dynamics == "new" and Overcooked(str(copy), dynamics="old").dynamics == "old"
    other = tmp_path / "cramped_room.layout"  # a paper layout's name on another grid
    soup = '"start_all_orders": [{"ingredients": ["onion", "onion", "onion"]}]'
    other.write_text('{"grid": """XXPXX\nO1 2D\nXXSXX""", "dynamics": "old", ' + soup + '}')
    assert Overcooked(str(other)).dynamics == "old"
    other.write_text('{"grid": """XXPXX\nO1 2D\nXXSXX"""}')
    assert Overcooked(str(other)).dynamics == "new"


@pytest.mark.parametrize("text,problem", [
    ("{'grid': 'XXX'", "not a Python dict literal"),
    ("[1, 2]", "one dict literal"),
    ("{'gird': 'X'}", "unknown keys"),
    ("{'grid': 'XPX\\nO1 2\\nXXX'}", "different lengths"),
    ("{'grid': 'XPXX\\nO1QD\\nXXXX'}", "unknown grid character 'Q'"),
    ("{'grid': 'XPXX\\nO3 D\\nXXXX'}", "players 1, 2"),
    ("{'grid': 'XPXXX\\n1X2 D\\nXXXXX'}", "edge"),
    ("{'grid': 'XPXXX\\nO12 D\\nXXXXX', 'start_all_orders': [{'ingredients': ['fish']}]}", "recipe"),
    ("{'grid': 'XPXXX\\nO12 D\\nXXXXX', 'onion_value': 3}", "together"),
    ("{'grid': 'XPXXX\\nO12 D\\nXSXXX', 'cook_time': 99999999999}", "cook time 99999999999"),
    ("{'grid': 'XPXXX\\nO12 D\\nXSXXX', 'delivery_reward': 1e999}", "value inf"),
    ("{'grid': 'XPXXX\\nO12 D\\nXSXXX', 'order_bonus': 'lots'}", "'order_bonus' must be a number"),
    ("{'grid': 'XPXXX\\nO12 D\\nXSXXX', 'onion_value': 1, 'tomato_value': [None]}", "'tomato_value' must be a number"),
    ("{'grid': 'XPXXX\\nO12 D\\nXSXXX', 'onion_time': 1, 'tomato_time': [None]}", "'tomato_time' must be a number"),
    ("{'grid': 'XPXXX\\nO12 D\\nXSXXX', 'recipe_times': 5, 'start_all_orders': [{'ingredients': ['onion']}]}",
     "one entry per order"),
    ("{'grid': 'XPXXX\\nO12 D\\nXSXXX', 'rew_shaping_params': {'PLACEMENT_IN_POT_REW': 'x', "
     "'DISH_PICKUP_REWARD': 3, 'SOUP_PICKUP_REWARD': 5}}", "rew_shaping_params"),
    ("{'grid': 'XPXXX\\nO12 D\\nXSXXX', 'start_state': {'players': []}}", "start_state"),
    ("{'grid': 'XPXXX\\nO12 D\\nXSXXX', 'dynamics': 'older'}", "'dynamics' must be 'old' or 'new'"),
])
def test_malformed_layout_names_file_and_problem(tmp_path, text, problem):
    path = tmp_path / "bad.layout"
    path.write_text(text)
    with pytest.raises(LayoutError) as err:
        Overcooked(str(path))  # parsed, then built (a start state is read by the game)
    assert str(path) in str(err.value) and problem in str(err.value)


def test_the_game_is_for_two_players():
    with pytest.raises(ValueError, match="cramped_room_single' has 1 players; this game is for two"):
        Overcooked("cramped_room_single")


def test_unknown_layout_name():
    with pytest.raises(LayoutError, match="unknown layout 'nowhere'"):
        load_layout("nowhere")


def test_a_networks_example_observation_is_its_observation_space():
    """example_obs (what networks are initialised with) comes from observation_space: same shape and dtype on
    every two-player layout."""
    from gamma_coop.overcooked import example_obs
    from gamma_coop.overcooked.state import LOSSLESS_CHANNEL_NAMES, LOSSLESS_CHANNELS
    assert LOSSLESS_CHANNELS == len(set(LOSSLESS_CHANNEL_NAMES)) == 26
    for name in layout_names():
        if load_layout(name).num_players != 2:
            continue
        game = Overcooked(name)
        for encoding in ("lossless", "featurized"):
            obs, space = example_obs(name, encoding), game.observation_space(encoding)
            assert (obs.shape, obs.dtype) == (space.shape, space.dtype), (name, encoding)

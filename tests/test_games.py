import pytest

from es_atari.atari.games import UnknownGameError, all_games, resolve_game


def test_fifty_games_with_ale_ids():
    games = all_games()
    assert len(games) == 50
    assert all(g.ale_id.startswith("ALE/") and g.ale_id.endswith("-v5") for g in games)


@pytest.mark.parametrize(
    "name, ale_id",
    [
        ("Pong", "ALE/Pong-v5"),
        ("Q*Bert", "ALE/Qbert-v5"),
        ("Montezuma's Revenge", "ALE/MontezumaRevenge-v5"),
        ("Up and Down", "ALE/UpNDown-v5"),
        ("River Raid", "ALE/Riverraid-v5"),
        ("ALE/Pong-v5", "ALE/Pong-v5"),
        ("BreakoutNoFrameskip-v4", "ALE/Breakout-v5"),
        ("space invaders", "ALE/SpaceInvaders-v5"),
    ],
)
def test_paper_names_and_ids_resolve(name, ale_id):
    assert resolve_game(name).ale_id == ale_id


def test_unknown_game_lists_close_matches():
    with pytest.raises(UnknownGameError) as err:
        resolve_game("Pongg")
    message = str(err.value)
    assert "'Pongg'" in message and "'Pong'" in message
    assert "\n" not in message

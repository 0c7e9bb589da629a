"""The Python API: docs/api.md's examples run as a doctest, and the API agrees with the CLI."""

import doctest
import json

import pytest

from sim import api

from test_cli import harvester


def test_the_api_page_examples_run_as_written(repo_root, monkeypatch):
    monkeypatch.chdir(repo_root)  # the examples read firmware/default_strategy.json
    result = doctest.testfile(str(repo_root / "docs" / "api.md"), module_relative=False, verbose=False,
                              optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 30
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples in docs/api.md failed"


def test_api_evaluate_is_evaluate_csv(repo_root, tmp_path):
    strategy = repo_root / "firmware" / "default_strategy.json"
    harvester("evaluate", strategy, "--runs", "6", "--seed", "4", "--robots", "3", "--csv", tmp_path / "e.csv")
    import pandas as pd

    cli = pd.read_csv(tmp_path / "e.csv")
    mine = api.evaluate(api.load_strategy(strategy), api.world("clustered", robots=3), runs=6, seed=4)
    for col in mine.columns:  # a CSV's empty cell reads back as NaN: the API's empty text
        if pd.api.types.is_string_dtype(mine[col]) and (mine[col] == "").all():
            cli[col] = cli[col].astype(object).fillna("")
    pd.testing.assert_frame_equal(mine, cli, check_dtype=False)


def test_api_evolve_is_harvester_evolve_and_calls_back_every_generation(tmp_path):
    harvester("evolve", "--distribution", "random", "--robots", "2", "--population", "6", "--generations", "3",
              "--evaluations", "1", "--seed", "8", "--workers", "1", "--out", tmp_path / "cli")
    seen = []
    best, history = api.evolve(api.world("random", robots=2), population=6, generations=3, evaluations=1,
                               seed=8, callbacks=[seen.append], out=tmp_path / "api")
    assert [r.generation for r in seen] == [0, 1, 2]
    assert seen[-1].best_hash == best.hash and seen[-1].best == best.fitness
    assert json.loads((tmp_path / "cli" / "strategy.json").read_text())["hash"] == best.hash
    assert (tmp_path / "cli" / "generations.csv").read_text() == (tmp_path / "api" / "generations.csv").read_text()
    assert history.best.tolist() == [r.best for r in seen]


def test_api_refuses_bad_input_with_user_errors():
    w = api.world("clustered", robots=2)
    with pytest.raises(api.UserError, match="runs"):
        api.evaluate("random-walk", w, runs=0)
    with pytest.raises(api.UserError, match="information"):
        api.world(information="maybe")
    with pytest.raises(api.UserError, match="unknown baseline"):
        api.baseline("levy-flight")
    with pytest.raises(api.UserError, match="empty range"):
        api.sweep("random-walk", {"robots": []}, w)
    with pytest.raises(api.UserError, match="unknown setting"):
        api.sweep("random-walk", {"p_q": [1]}, w)


def test_the_default_strategy_loads_by_name_from_any_folder(tmp_path, monkeypatch, repo_root):
    from sim import api
    from sim.strategy import load_strategy

    by_file = load_strategy(repo_root / "firmware" / "default_strategy.json")
    monkeypatch.chdir(tmp_path)  # no firmware/ here
    for s in (api.load_strategy("default"), load_strategy("default")):
        assert s.hash == by_file.hash and s.conditions == by_file.conditions
    (tmp_path / "default").write_text("not a strategy")  # a name means the same in any folder
    assert api.load_strategy("default").hash == by_file.hash
    with pytest.raises(api.UserError, match="no such strategy file nor baseline"):
        api.load_strategy("defaults")

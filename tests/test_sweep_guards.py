"""issue 11: a section key (ppo.*, madqn.*, heuristics.*, solver.*) in a sweep cell whose method
does not read it is refused when the experiment file is read, before any cell runs: exit 2, one
line naming the file and the key, nothing written."""

from pathlib import Path

import pytest

from compare.engine.cli import main as sweep_main
from compare.experiments import load_experiment
from mfg.runs.config import UserInputError

ROOT = Path(__file__).resolve().parents[1]


def experiment_file(folder: Path, methods: list[str], set_lines: str = "",
                    grid_lines: str = "num_uavs = [2]") -> Path:
    path = folder / "exp.toml"
    quoted = ", ".join(f'"{m}"' for m in methods)
    path.write_text(f'title = "t"\nfigure = "aoi_vs"\nx = "num_uavs"\nmethods = [{quoted}]\n'
                    f'seeds = [0]\n[set]\nnum_sensors = 8\nepisode_slots = 10\n{set_lines}\n'
                    f'[grid]\n{grid_lines}\n[budget]\neval_episodes = 2\n')
    return path


def test_a_ppo_key_on_a_heuristic_is_refused_before_any_cell_runs(tmp_path, capsys):
    # In process (tests/test_sweep.py runs the command itself for its exit code)
    exp = experiment_file(tmp_path, ["greedy", "mfhppo"], '"ppo.lr" = 0.001')
    out = tmp_path / "out"
    assert sweep_main([str(exp), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("mfaoi-sweep: error:")
    assert str(exp) in err and "'ppo.lr'" in err and "'greedy'" in err
    assert not out.exists()


@pytest.mark.parametrize(("methods", "set_lines", "grid_lines", "key"), [
    (["rstd"], '"madqn.lr" = 0.001', "num_uavs = [2]", "madqn.lr"),
    (["madqn"], '"ppo.clip" = 0.3', "num_uavs = [2]", "ppo.clip"),
    (["ppo"], "", 'num_uavs = [2]\n"heuristics.namas_radius" = [100.0, 200.0]',
     "heuristics.namas_radius"),
    (["greedy"], '"solver.n" = 64', "num_uavs = [2]", "solver.n"),
    (["mfg"], '"heuristics.namas_radius" = 100.0', "num_uavs = [2]", "heuristics.namas_radius"),
    (["mfhppo-nolstm"], '"ppo.use_lstm" = true', "num_uavs = [2]", "ppo.use_lstm"),
])
def test_section_keys_must_apply_to_every_method(tmp_path, methods, set_lines, grid_lines, key):
    exp = experiment_file(tmp_path, methods, set_lines, grid_lines)
    with pytest.raises(UserInputError) as err:
        load_experiment(exp)
    assert str(exp) in str(err.value) and repr(key) in str(err.value)


def test_section_keys_for_their_own_methods_are_accepted(tmp_path):
    for methods, line in ((["mfhppo", "ppo"], '"ppo.clip" = 0.3'),
                          (["madqn"], '"madqn.lr" = 0.001'),
                          (["rstd", "namas"], '"heuristics.namas_radius" = 100.0'),
                          (["mfg"], '"solver.n" = 64'),
                          (["mfhppo"], '"ppo.use_lstm" = true')):  # restates mfhppo's own
        assert load_experiment(experiment_file(tmp_path, methods, line)).methods == tuple(methods)
    from rl.methods import SECTION_METHODS

    assert set(SECTION_METHODS) == {"heuristics", "ppo", "madqn", "solver"}


def test_the_shipped_experiments_pass_the_check():
    for path in sorted((ROOT / "experiments").glob("*.toml")):
        load_experiment(path)

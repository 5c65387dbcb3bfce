"""The Python package against the project's own simulator: Gymnasium's checker, trajectories
bit-identical to `buoy sim rollout`, the golden trajectories, the vector environment's
autoreset, the policy inputs' history, the reference controllers, and refused input.

`buoy sim rollout` is run from `$BUOY` (else target/release/buoy or target/debug/buoy of this
checkout); without it the comparison fails rather than skips."""

import csv
import json
import os
import subprocess
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import buoy
from buoy import BuoyEnv, BuoyVectorEnv, Controller, env_seed

ROOT = Path(__file__).resolve().parents[2]
GOLDEN = ROOT / "sim" / "tests" / "golden"
# The rollouts read no config but the one a test names, over the `paper` preset: its `[env]` is
# the specification's, which the package starts from (`buoy sim rollout` starts from `default`).
ENV = {k: v for k, v in os.environ.items() if k != "BUOY_CONFIG"}
SPEC = ["--preset", "paper"]


def buoy_bin() -> str:
    for cand in (os.environ.get("BUOY"), ROOT / "target/release/buoy", ROOT / "target/debug/buoy"):
        if cand and Path(cand).is_file():
            return str(cand)
    pytest.fail("no buoy binary: build it (cargo build) or set BUOY")


def rollout_csv(tmp_path, mode, seed, actions, config=None):
    """`buoy sim rollout` replaying `actions`: its trajectory rows, floats parsed exactly."""
    acts = tmp_path / "actions.txt"
    acts.write_text("".join(f"{a}\n" for a in actions))
    out = tmp_path / "trajectory.csv"
    cmd = [buoy_bin(), "sim", "rollout", *SPEC, "--env", mode, "--seed", str(seed),
           "--actions", str(acts), "--csv", str(out), "--json"]
    if config is not None:
        cmd += ["--config", str(config)]
    subprocess.run(cmd, check=True, stdout=subprocess.PIPE, env=ENV)
    with open(out) as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


@pytest.mark.parametrize("mode,seed", [("path1", 0), ("path2", 0), ("env2", 3), ("env1", 11)])
def test_a_seed_and_actions_give_what_buoy_sim_rollout_gives_to_the_last_bit(tmp_path, mode, seed):
    actions = np.random.default_rng(seed + 100).integers(0, 5, size=100)
    rows = rollout_csv(tmp_path, mode, seed, actions)
    env = BuoyEnv(mode)
    obs, info = env.reset(seed=seed)
    for t, (a, row) in enumerate(zip(actions, rows, strict=True)):
        obs, reward, terminated, truncated, info = env.step(a)
        want = [row[f"obs_{i}"] for i in range(11)]
        assert info["raw_obs"].tolist() == want, f"step {t + 1}"
        assert obs.tolist() == np.asarray(want, dtype=np.float32).tolist()
        assert reward == row["reward"]
        for key, col in [("r_base", "r_base"), ("r_bonus", "r_bonus"), ("r_rope", "r_rope"),
                         ("l_ab", "l_ab"), ("l_bc_a", "l_bc_a"), ("l_bc_l", "l_bc_l"),
                         ("r_bc_len", "r_bc_len"), ("depth", "depth"),
                         ("winch_tension", "winch_tension"), ("streak", "streak"), ("t", "step")]:
            assert info[key] == row[col], f"{key} at step {t + 1}"
        assert not terminated
        assert truncated == (t + 1 == env.horizon)


def test_the_history_inputs_match_the_rust_rollout_and_have_the_configured_length(tmp_path):
    cfg = tmp_path / "buoy.toml"
    cfg.write_text("[env]\nmu = 5.0\n[env.policy_input]\nprevious_actions = 2\n"
                   "previous_observations = 1\nrelative = true\n[sac]\nbatch_size = 64\n")
    env = BuoyEnv("env2", config=cfg)
    assert env.observation_space.shape == (11 + 4 + 2 * 5 + 11,)
    actions = [1, 3, 3, 0, 4, 2]
    rows = rollout_csv(tmp_path, "env2", 5, actions, config=cfg)
    prev, info = env.reset(seed=5)
    first = prev
    for k, (a, row) in enumerate(zip(actions, rows)):
        obs, reward, *_ , info = env.step(a)
        raw = info["raw_obs"]
        assert raw.tolist() == [row[f"obs_{i}"] for i in range(11)]
        assert reward == row["reward"]
        # s, then the robot relative to the buoy, the last two actions one-hot, the last input.
        assert obs[:11].tolist() == raw.astype(np.float32).tolist()
        rel = [(raw[2] - raw[0]) * 10, (raw[3] - raw[1]) * 10]
        assert obs[11:13].tolist() == np.asarray(rel, dtype=np.float32).tolist()
        onehot = np.zeros(10, dtype=np.float32)
        onehot[a] = 1
        if k > 0:
            onehot[5 + actions[k - 1]] = 1
        assert obs[15:25].tolist() == onehot.tolist()
        assert obs[25:].tolist() == prev[:11].tolist()
        prev = obs
    # A reset starts with no past: the previous observation is the first one repeated.
    again, _ = env.reset(seed=5)
    assert again.tolist() == first.tolist()
    assert again[15:25].tolist() == [0.0] * 10 and again[25:].tolist() == again[:11].tolist()


@pytest.mark.parametrize("name", sorted(p.stem for p in GOLDEN.glob("*.json")))
def test_the_golden_trajectories_pass_through_the_python_api(name):
    doc = json.loads((GOLDEN / f"{name}.json").read_text())
    for mu, key in [(1.0, "rewards_mu1"), (5.0, "rewards_mu5")]:
        env = BuoyEnv(doc["mode"], mu=mu)
        _, info = env.reset(seed=0)
        np.testing.assert_allclose(info["raw_obs"], doc["reset"]["obs"], rtol=0, atol=1e-12)
        errors = []
        for t, a in enumerate(doc["actions"]):
            _, r, _, truncated, info = env.step(a)
            np.testing.assert_allclose(info["raw_obs"], doc["obs"][t], rtol=0, atol=1e-12)
            np.testing.assert_allclose([info["l_ab"], info["l_bc_a"], info["l_bc_l"]], doc["l"][t],
                                       rtol=0, atol=1e-12)
            np.testing.assert_allclose(info["depth"], doc["depth"][t], rtol=0, atol=1e-12)
            want = [doc[key][k][t] for k in ("r_base", "r_bonus", "r_rope", "r")]
            np.testing.assert_allclose([info["r_base"], info["r_bonus"], info["r_rope"], r], want,
                                       rtol=0, atol=1e-12)
            errors.append(info["tracking_error"])
        assert truncated
        assert abs(np.mean(errors) - doc["tracking_error"]) <= 1e-12


def test_gymnasium_checker_passes_and_make_builds_both_interfaces():
    check_env(BuoyEnv("env2"), skip_render_check=True)
    env = gymnasium.make("buoy/Buoy-v0", env="path1", mu=5.0)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert env.unwrapped.mode == "path1"
    vec = gymnasium.make_vec("buoy/Buoy-v0", num_envs=4, vectorization_mode="vector_entry_point",
                             env="env1")
    obs, _ = vec.reset(seed=2)
    assert obs.shape == (4, 11) and obs.dtype == np.float32
    assert vec.observation_space.contains(obs)


def test_vector_env_i_is_the_single_env_seeded_env_seed_and_autoresets_in_the_same_step():
    n, seed, horizon = 5, 9, 30
    vec = BuoyVectorEnv(n, env="env2", seed=seed, horizon=horizon,
                        policy_input={"previous_actions": 1})
    singles = [BuoyEnv("env2", horizon=horizon, policy_input={"previous_actions": 1})
               for _ in range(n)]
    obs, _ = vec.reset(seed=seed)
    for i, e in enumerate(singles):
        o, _ = e.reset(seed=env_seed(seed, i))
        assert obs[i].tolist() == o.tolist()
    rng = np.random.default_rng(0)
    for t in range(2 * horizon + 3):
        actions = rng.integers(0, 5, size=n)
        obs, rewards, term, trunc, info = vec.step(actions)
        assert not term.any()
        assert trunc.all() == ((t + 1) % horizon == 0)
        for i, e in enumerate(singles):
            o, r, _, tr, inf = e.step(actions[i])
            assert rewards[i] == r and info["raw_obs"][i].tolist() == inf["raw_obs"].tolist()
            assert info["tracking_error"][i] == inf["tracking_error"]
            if tr:
                # The final input is kept for bootstrapping; the returned one is the new s_0,
                # exactly what the single environment's unseeded reset gives.
                assert info["_final_obs"][i] and info["final_obs"][i].tolist() == o.tolist()
                o, _ = e.reset()
            assert obs[i].tolist() == o.tolist(), f"env {i} at step {t + 1}"
        if not trunc.any():
            assert "final_obs" not in info


def test_two_threads_step_the_same_trajectories_as_one():
    a = BuoyVectorEnv(20, env="env2", seed=4, threads=1)
    b = BuoyVectorEnv(20, env="env2", seed=4, threads=2)
    rng = np.random.default_rng(1)
    for _ in range(50):
        acts = rng.integers(0, 5, size=20)
        oa, ra, *_ = a.step(acts)
        ob, rb, *_ = b.step(acts)
        assert oa.tobytes() == ob.tobytes() and ra.tobytes() == rb.tobytes()


def test_the_reference_controllers_score_what_the_rust_rollout_scores(tmp_path):
    for kind, horizon in [("greedy", 8), ("mpc", 3)]:
        ctl = Controller(kind, horizon=horizon)
        env = BuoyEnv("path1")
        _, info = env.reset(seed=0)
        errors, actions = [], []
        truncated = False
        while not truncated:
            a = ctl.act(info["raw_obs"])
            actions.append(a)
            _, _, _, truncated, info = env.step(a)
            errors.append(info["tracking_error"])
        args = [buoy_bin(), "sim", "rollout", *SPEC, "--env", "path1", "--controller", kind,
                "--mpc-horizon", str(horizon), "--json"]
        out = subprocess.run(args, check=True, stdout=subprocess.PIPE, text=True,
                             env=ENV).stdout
        summary = json.loads(out)
        assert summary["steps"] == len(errors)
        assert abs(summary["tracking_error"] - float(np.mean(errors))) <= 1e-12, kind
    assert Controller("mpc").name == "mpc-h8"


def test_bad_input_is_refused_with_a_clear_error_and_the_environment_keeps_working():
    env = BuoyEnv("path1")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be in 0..5, got 7"):
        env.step(7)
    with pytest.raises(ValueError, match="got -1"):
        env.step(-1)
    obs, *_ = env.step(0)
    assert np.isfinite(obs).all()
    with pytest.raises(ValueError, match="unknown environment"):
        BuoyEnv("path3")
    with pytest.raises(ValueError, match="unknown field `mue`"):
        BuoyEnv("env1", mue=5.0)
    with pytest.raises(ValueError, match="horizon"):
        BuoyEnv("env1", horizon=0)
    vec = BuoyVectorEnv(3, env="env1")
    with pytest.raises(ValueError, match="expected 3 actions"):
        vec.step(np.zeros(4, dtype=np.int64))
    with pytest.raises(ValueError, match="action must be in 0..5"):
        vec.step(np.array([0, 5, 0]))
    obs, *_ = vec.step(np.array([0, 1, 2]))
    assert obs.shape == (3, 11)
    with pytest.raises(ValueError, match="not finite"):
        Controller("greedy").act([float("nan")] + [0.0] * 10)
    with pytest.raises(ValueError, match="11 values"):
        Controller("greedy").act([0.0] * 5)
    with pytest.raises(ValueError, match="unknown controller"):
        Controller("pid")
    # After the horizon, stepping needs a reset.
    short = BuoyEnv("env1", horizon=2)
    short.reset(seed=1)
    short.step(0)
    short.step(0)
    with pytest.raises(ValueError, match="call reset"):
        short.step(0)
    short.reset()
    short.step(0)


def rollout_csv_continuous(tmp_path, mode, seed, commands):
    """`buoy sim rollout --action-space continuous` replaying `commands` (pairs)."""
    acts = tmp_path / "commands.txt"
    acts.write_text("".join(f"{float(x)!r} {float(y)!r}\n" for x, y in commands))
    out = tmp_path / "trajectory.csv"
    cmd = [buoy_bin(), "sim", "rollout", *SPEC, "--env", mode, "--seed", str(seed),
           "--action-space", "continuous", "--actions", str(acts), "--csv", str(out), "--json"]
    subprocess.run(cmd, check=True, stdout=subprocess.PIPE, env=ENV)
    with open(out) as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


@pytest.mark.parametrize("mode,seed", [("path1", 0), ("env2", 3)])
def test_continuous_actions_give_what_buoy_sim_rollout_gives_to_the_last_bit(tmp_path, mode, seed):
    rng = np.random.default_rng(seed + 7)
    # Some inside the disc, some beyond it (taken onto its edge).
    commands = rng.uniform(-1.3, 1.3, size=(100, 2))
    rows = rollout_csv_continuous(tmp_path, mode, seed, commands)
    env = BuoyEnv(mode, action_space="continuous")
    assert isinstance(env.action_space, gymnasium.spaces.Box) and env.action_space.shape == (2,)
    env.reset(seed=seed)
    for t, (a, row) in enumerate(zip(commands, rows, strict=True)):
        obs, reward, _, truncated, info = env.step(a)
        assert info["raw_obs"].tolist() == [row[f"obs_{i}"] for i in range(11)], f"step {t + 1}"
        assert reward == row["reward"]
        assert [row["action_x"], row["action_y"]] == a.tolist()
    assert truncated


def test_the_continuous_vector_env_and_controllers():
    n = 4
    vec = BuoyVectorEnv(n, env="env2", seed=3, action_space="continuous")
    singles = [BuoyEnv("env2", action_space="continuous") for _ in range(n)]
    assert vec.single_action_space.shape == (2,) and vec.action_space.shape == (n, 2)
    vec.reset(seed=3)
    for i, e in enumerate(singles):
        e.reset(seed=env_seed(3, i))
    rng = np.random.default_rng(2)
    for _ in range(30):
        acts = rng.uniform(-1, 1, size=(n, 2))
        obs, rewards, *_ = vec.step(acts)
        for i, e in enumerate(singles):
            o, r, *_ = e.step(acts[i])
            assert obs[i].tolist() == o.tolist() and rewards[i] == r
    with pytest.raises(ValueError, match="must be finite"):
        vec.step(np.array([[0.0, np.nan]] * n))
    with pytest.raises(ValueError, match="expected 4 actions"):
        vec.step(np.zeros((3, 2)))
    # The sampling MPC over the disc beats the five-action search on path1.
    errors = {}
    for kind in ["cem", "mpc"]:
        ctl = Controller(kind, horizon=3 if kind == "mpc" else None,
                         config=buoy.env_config(action_space="continuous"))
        env = BuoyEnv("path1", action_space="continuous")
        _, info = env.reset(seed=0)
        errs, truncated = [], False
        while not truncated:
            a = ctl.act(info["raw_obs"])
            assert isinstance(a, tuple) and len(a) == 2
            _, _, _, truncated, info = env.step(a)
            errs.append(info["tracking_error"])
        errors[kind] = float(np.mean(errs))
    assert errors["cem"] < 0.8 * errors["mpc"], errors
    assert Controller("cem", config=buoy.env_config(action_space="continuous")).name == "cem-h2"
    with pytest.raises(ValueError, match="cannot act in the config's action space, discrete"):
        Controller("cem")
    env = BuoyEnv("path1", action_space="continuous")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="two numbers"):
        env.step(3)
    with pytest.raises(ValueError, match="must be finite"):
        env.step([float("inf"), 0.0])
    check_env(BuoyEnv("env2", action_space="continuous"), skip_render_check=True)


def test_the_package_says_what_it_is():
    assert buoy.NUM_ACTIONS == 5 and buoy.RAW_OBS_DIM == 11 and buoy.ACTION_DIM == 2
    assert "tracking_error" in buoy.STEP_FIELDS
    assert "horizon = 100" in BuoyEnv("env1").config_toml


def test_the_continuous_box_is_float32_and_a_float32_command_is_the_same_command_widened():
    env = BuoyEnv("path1", action_space="continuous")
    assert env.action_space.dtype == np.float32
    with_f32, with_f64 = BuoyEnv("path1", action_space="continuous"), BuoyEnv("path1", action_space="continuous")
    with_f32.reset(seed=4)
    with_f64.reset(seed=4)
    rng = np.random.default_rng(2)
    for _ in range(20):
        a = rng.uniform(-1, 1, size=2).astype(np.float32)
        got = with_f32.step(a)
        want = with_f64.step(a.astype(np.float64))
        assert got[0].tolist() == want[0].tolist() and got[1] == want[1]
    vec = BuoyVectorEnv(3, env="env2", seed=1, action_space="continuous")
    vec.reset(seed=1)
    assert vec.single_action_space.dtype == np.float32
    obs, *_ = vec.step(vec.action_space.sample())
    assert obs.shape == (3, 11)


def test_a_finer_discrete_set_is_a_wider_discrete_space():
    env = BuoyEnv("path1", action_space="discrete17")
    assert env.action_space == gymnasium.spaces.Discrete(17)
    env.reset(seed=0)
    env.step(16)
    with pytest.raises(ValueError, match=r"0\.\.17"):
        env.step(17)
    check_env(env, skip_render_check=True)

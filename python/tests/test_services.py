"""The Python clients against real servers: `buoy replay` and `buoy learner` processes on
127.0.0.1:0, with a bearer token. Rows come back as they went in; bad batches and wrong tokens
are refused with the server's reason and store nothing; the example Python actor drives a Rust
learner, which trains on its transitions and publishes weights it adopts; `Policy` runs those
weights in NumPy as the learner's network does."""

import json
import subprocess
import sys
from pathlib import Path

import grpc
import numpy as np
import pytest

import buoy
from buoy.services import Policy, PolicyClient, ReplayClient, Transitions, read_safetensors
from test_env import ENV, buoy_bin

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "python" / "examples"))
import python_actor  # noqa: E402

TOKEN = "python-client-token"
TINY = """
[sac]
hidden = [16, 16]
batch_size = 16

[learner]
eval_every = 100000
checkpoint_every = 100000
log_every = 20
publish_every = 5

[learner.eval]
episodes = 1
"""


class Process:
    """A `buoy` role started on port 0; `ready` is its ready line."""

    def __init__(self, args, tmp_path, name):
        self.log = open(tmp_path / f"{name}.log", "w")
        self.proc = subprocess.Popen([buoy_bin(), *args], stdout=subprocess.PIPE,
                                     stderr=self.log, text=True, env=ENV)
        line = self.proc.stdout.readline()
        if not line:
            self.proc.wait(10)
            raise RuntimeError(f"{name} exited ({self.proc.returncode}): "
                               f"{(tmp_path / f'{name}.log').read_text()[-2000:]}")
        self.ready = json.loads(line)
        self.url = f"http://{self.ready['listening']}"

    def stop(self):
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.log.close()


@pytest.fixture
def token_file(tmp_path):
    f = tmp_path / "token"
    f.write_text(TOKEN + "\n")
    return str(f)


def rows(n, dim, start):
    k = np.arange(start, start + n, dtype=np.float32)
    obs = np.repeat(k[:, None], dim, axis=1) + np.linspace(0, 0.5, dim, dtype=np.float32)
    return Transitions(obs=obs, action=(np.arange(n) % 5).astype(np.uint32), reward=-k / 10,
                       next_obs=obs + 1, terminated=np.zeros(n, bool),
                       truncated=np.arange(n) % 7 == 6)


def test_the_replay_client_inserts_samples_and_is_refused_what_the_server_refuses(tmp_path,
                                                                                 token_file):
    replay = Process(["replay", "--listen", "127.0.0.1:0", "--min-size", "1",
                      "--auth-token-file", token_file], tmp_path, "replay")
    try:
        rc = ReplayClient(replay.url, token_file=token_file, timeout_s=20)
        dim = rc.info().obs_dim
        assert dim == 15  # the default preset's policy input: s and the relative offset
        batches = [rows(10, dim, 10 * b) for b in range(3)]
        acks = rc.insert(batches, actor_id=7)
        assert [a.first_key for a in acks] == [0, 10, 20] and all(a.items == 10 for a in acks)
        info = rc.info()
        assert info.size == 30 and info.inserted_total == 30
        by_key = {k: (b, i) for b in range(3) for i, k in enumerate(range(10 * b, 10 * b + 10))}
        for s in rc.sample(16, num_batches=2):
            t = s.transitions
            assert len(t) == 16 and (s.weight == 1).all() and not s.prioritized
            for j, key in enumerate(s.keys):
                b, i = by_key[int(key)]
                want = batches[b]
                assert t.obs[j].tobytes() == want.obs[i].tobytes()
                assert t.next_obs[j].tobytes() == want.next_obs[i].tobytes()
                assert t.action[j] == want.action[i] and t.reward[j] == want.reward[i]
                assert t.truncated[j] == want.truncated[i]

        bad = rows(4, dim, 100)
        bad.obs[2, 3] = np.nan
        with pytest.raises(grpc.RpcError) as e:
            rc.insert(bad)
        assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
        assert "finite" in e.value.details() or "NaN" in e.value.details()
        with pytest.raises(grpc.RpcError) as e:
            rc.insert(rows(4, dim - 1, 0))
        assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
        wrong = ReplayClient(replay.url, token="not-the-token", timeout_s=10)
        with pytest.raises(grpc.RpcError) as e:
            wrong.info()
        assert e.value.code() == grpc.StatusCode.UNAUTHENTICATED
        # Nothing of the refused batches was stored, and the server still serves.
        assert rc.info().size == 30
        rc.close()
        wrong.close()
    finally:
        replay.stop()


def test_a_python_actor_feeds_a_rust_learner_that_trains_and_publishes_what_it_adopts(
        tmp_path, token_file):
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY)
    # The rate limiter ties the learner to the actor: at most 2 samples per inserted row
    # beyond a slack of 64, so every update waits for the Python actor's rows.
    replay = Process(["replay", "--listen", "127.0.0.1:0", "--min-size", "64",
                      "--samples-per-insert", "2", "--error-buffer", "64",
                      "--auth-token-file", token_file], tmp_path, "replay")
    run = tmp_path / "run"
    learner = None
    try:
        learner = Process(["learner", "--replay", replay.url, "--listen", "127.0.0.1:0",
                           "--run-dir", str(run), "--config", str(cfg),
                           "--auth-token-file", token_file], tmp_path, "learner")
        out = python_actor.run(replay.url, learner.url, str(run / "config.toml"), envs=8,
                               steps=150, insert_rows=64, token_file=token_file,
                               log=lambda m: None)
        assert out["acked"] == out["inserted"] == 8 * 150
        assert out["episodes"] == 8  # 150 steps: one finished episode per environment
        # The learner trained on the Python actor's rows and the actor adopted its new weights.
        assert out["versions"][-1] > out["versions"][0] >= 1, out
        with PolicyClient(learner.url, token_file=token_file) as pc:
            status = pc.status()
            assert status.updates > 0 and status.env_steps == out["env_steps"]
            assert status.episodes == out["episodes"]
            newest = pc.get()
            assert newest.version >= out["versions"][-1] and newest.obs_dim == 15
        with ReplayClient(replay.url, token_file=token_file) as rc:
            assert rc.info().inserted_total == out["inserted"]
        learner.proc.terminate()
        assert learner.proc.wait(60) == 0
        summary = json.loads(learner.proc.stdout.read().strip().splitlines()[-1])
        assert summary["updates"] >= status.updates and summary["env_steps"] == out["env_steps"]

        # The published weights in NumPy: Policy is the learner's network (input scale, linear
        # layers with ReLU between), checked layer by layer.
        tensors = newest.tensors
        x = np.random.default_rng(0).normal(size=(32, 15)).astype(np.float32)
        h = np.maximum((x * tensors["policy.input_scale"]) @ tensors["policy.layers.0.weight"].T
                       + tensors["policy.layers.0.bias"], 0)
        h = np.maximum(h @ tensors["policy.layers.1.weight"].T + tensors["policy.layers.1.bias"], 0)
        want = h @ tensors["policy.layers.2.weight"].T + tensors["policy.layers.2.bias"]
        z = newest.logits(x)
        assert z.shape == (32, 17) and np.allclose(z, want, atol=1e-5)  # the default preset: discrete17
        assert (newest.act(x) == want.argmax(axis=1)).all()
        with pytest.raises(ValueError, match="takes 15 inputs"):
            newest.logits(np.zeros((2, 11), np.float32))
        saved = Policy.load(str(run / "checkpoints" / "best" / "policy.safetensors"))
        assert saved.obs_dim == 15 and saved.version >= 1
    finally:
        if learner is not None:
            learner.stop()
        replay.stop()


def test_bytes_that_are_not_a_policy_are_an_error():
    with pytest.raises(ValueError, match="safetensors"):
        Policy.from_bytes(b"\x10\x00")
    with pytest.raises(ValueError, match="header"):
        Policy.from_bytes((1000).to_bytes(8, "little") + b"{}")
    with pytest.raises(ValueError, match="not a policy"):
        Policy.from_bytes((2).to_bytes(8, "little") + b"{}")


def _safetensors(tensors: dict[str, np.ndarray], metadata: dict[str, str], dtype: str = "F32") -> bytes:
    """The bytes of a safetensors file holding `tensors` (stored as `dtype`, F32 or F16) and
    `metadata`."""
    header, data, offset = {"__metadata__": metadata}, b"", 0
    for name, t in tensors.items():
        raw = np.ascontiguousarray(t, dtype={"F32": "<f4", "F16": "<f2"}[dtype]).tobytes()
        header[name] = {"dtype": dtype, "shape": list(t.shape), "data_offsets": [offset, offset + len(raw)]}
        data, offset = data + raw, offset + len(raw)
    h = json.dumps(header).encode()
    return len(h).to_bytes(8, "little") + h + data


def test_f16_weights_read_as_their_f32_values_and_other_dtypes_are_refused():
    # What a learner with `learner.publish_dtype = "f16"` publishes: each value rounded to
    # f16, read back widened to f32.
    w = np.array([[0.5, -1.25], [3.0e-3, 7.0]], np.float32)
    tensors, meta = read_safetensors(_safetensors({"w": w}, {"k": "v"}, "F16"))
    assert meta == {"k": "v"} and tensors["w"].dtype == np.float32
    assert np.array_equal(tensors["w"], w.astype(np.float16).astype(np.float32))
    assert np.allclose(tensors["w"], w, rtol=2.0 ** -11)
    bad = _safetensors({"w": w}, {}).replace(b'"F32"', b'"I32"')
    with pytest.raises(ValueError, match="expected F32 or F16"):
        read_safetensors(bad)


def test_a_continuous_policy_acts_with_commands_the_continuous_environment_takes():
    # A gaussian:2 head's four outputs are [μ, ρ]: the greedy action is the squashed mean
    # tanh(‖μ‖) μ / ‖μ‖, not an argmax over the four.
    rng = np.random.default_rng(1)
    w0, b0 = rng.normal(size=(8, 11)).astype(np.float32), rng.normal(size=8).astype(np.float32)
    w1, b1 = rng.normal(size=(4, 8)).astype(np.float32), rng.normal(size=4).astype(np.float32)
    tensors = {"policy.input_scale": np.ones(11, np.float32), "policy.layers.0.weight": w0,
               "policy.layers.0.bias": b0, "policy.layers.1.weight": w1, "policy.layers.1.bias": b1}
    p = Policy.from_bytes(_safetensors(tensors, {"policy_head": "gaussian:2"}))
    assert p.continuous and p.size == 2
    x = rng.normal(size=(5, 11)).astype(np.float32)
    mu = (np.maximum(x @ w0.T + b0, 0) @ w1.T + b1)[:, :2].astype(np.float64)
    r = np.linalg.norm(mu, axis=1, keepdims=True)
    a = p.act(x)
    assert a.shape == (5, 2) and a.dtype == np.float32
    assert np.allclose(a, np.tanh(r) * mu / r, atol=1e-6)
    # A draw far out in the tail saturates tanh: on the disc's edge, never past it.
    draws = p.act(x, greedy=False, rng=rng)
    assert (np.linalg.norm(draws.astype(np.float64), axis=1) <= 1 + 1e-6).all()
    assert not np.allclose(draws, a), "a draw is not the mean"
    env = buoy.BuoyEnv("path1", action_space="continuous")
    obs, _ = env.reset(seed=0)
    command = p.act(obs)
    assert env.action_space.contains(command)
    env.step(command)
    # A categorical head over a finer set is as wide as its set.
    w1 = rng.normal(size=(17, 8)).astype(np.float32)
    tensors.update({"policy.layers.1.weight": w1, "policy.layers.1.bias": np.zeros(17, np.float32)})
    p = Policy.from_bytes(_safetensors(tensors, {"policy_head": "categorical:17"}))
    assert not p.continuous and p.act(x).max() < 17
    with pytest.raises(ValueError, match="17 outputs"):
        Policy.from_bytes(_safetensors(tensors, {"policy_head": "gaussian:2"}))

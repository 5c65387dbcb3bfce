"""Python clients of the project's gRPC services (``proto/``, stubs in ``buoy.v1``): the replay
buffer (``ReplayClient``: insert, sample, info) and the learner's policy service
(``PolicyClient``: the newest weights, status, episode reports), with the shared bearer token
and TLS the servers take (``--auth-token-file``, ``--tls-cert``). ``Policy`` runs the weights it
fetched in NumPy, or hands them to PyTorch as a ``state_dict``.

Needs the ``services`` extra: ``pip install 'buoy[services]'`` (grpcio, protobuf).
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field
from typing import Iterable, Iterator

import grpc
import numpy as np

from .v1 import policy_pb2, policy_pb2_grpc, replay_pb2, replay_pb2_grpc

#: Messages are limited to 16 MiB on both ends, as the servers limit them.
MAX_MESSAGE_BYTES = 16 * 1024 * 1024


def _channel(address: str, tls_ca: str | bytes | None) -> grpc.Channel:
    """A channel to ``address`` (``host:port``, ``http://host:port`` or ``https://host:port``);
    TLS when the scheme is https or a CA (a PEM file's path or its bytes) is given."""
    secure = address.startswith("https://") or tls_ca is not None
    target = address.split("://", 1)[-1].rstrip("/")
    options = [
        ("grpc.max_send_message_length", MAX_MESSAGE_BYTES),
        ("grpc.max_receive_message_length", MAX_MESSAGE_BYTES),
    ]
    if not secure:
        return grpc.insecure_channel(target, options=options)
    ca = tls_ca
    if isinstance(ca, str):
        with open(ca, "rb") as f:
            ca = f.read()
    return grpc.secure_channel(target, grpc.ssl_channel_credentials(root_certificates=ca), options)


def _metadata(token: str | None, token_file: str | None) -> tuple:
    if token is None and token_file is not None:
        with open(token_file) as f:
            token = f.read().strip()
    return (("authorization", f"Bearer {token}"),) if token else ()


class _Client:
    def __init__(self, address, token=None, token_file=None, tls_ca=None, timeout_s=30.0):
        self.address = address
        self._channel = _channel(address, tls_ca)
        self._metadata = _metadata(token, token_file)
        self.timeout_s = timeout_s

    def close(self) -> None:
        self._channel.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# ---------------------------------------------------------------------------------------------
# Replay


@dataclass
class Transitions:
    """A columnar batch of transitions, as the replay stores them: ``obs``/``next_obs``
    ``[rows, obs_dim]`` float32, ``action`` uint32, ``reward`` float32, the two end flags, and
    for n-step rows the number of steps each summed (empty: one step each)."""

    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    steps: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.uint32))

    def __len__(self) -> int:
        return len(self.action)

    def to_proto(self, policy_version: int = 0, actor_id: int = 0) -> replay_pb2.TransitionBatch:
        obs = np.ascontiguousarray(self.obs, dtype="<f4")
        next_obs = np.ascontiguousarray(self.next_obs, dtype="<f4")
        if obs.ndim != 2 or next_obs.shape != obs.shape:
            raise ValueError(f"obs {obs.shape} and next_obs {next_obs.shape} must be one [rows, dim] shape")
        return replay_pb2.TransitionBatch(
            obs_dim=obs.shape[1],
            obs=obs.tobytes(),
            next_obs=next_obs.tobytes(),
            action=np.asarray(self.action, dtype=np.uint32).tolist(),
            reward=np.asarray(self.reward, dtype=np.float32).tolist(),
            terminated=np.asarray(self.terminated, dtype=bool).tolist(),
            truncated=np.asarray(self.truncated, dtype=bool).tolist(),
            policy_version=policy_version,
            actor_id=actor_id,
            steps=np.asarray(self.steps, dtype=np.uint32).tolist(),
        )

    @staticmethod
    def from_proto(b: replay_pb2.TransitionBatch) -> "Transitions":
        dim = b.obs_dim
        return Transitions(
            obs=np.frombuffer(b.obs, dtype="<f4").reshape(-1, dim),
            action=np.asarray(b.action, dtype=np.uint32),
            reward=np.asarray(b.reward, dtype=np.float32),
            next_obs=np.frombuffer(b.next_obs, dtype="<f4").reshape(-1, dim),
            terminated=np.asarray(b.terminated, dtype=bool),
            truncated=np.asarray(b.truncated, dtype=bool),
            steps=np.asarray(b.steps, dtype=np.uint32),
        )


@dataclass
class Sample:
    """One sampled batch: the transitions, their keys, the probability each was drawn with,
    importance weights (all 1 for uniform sampling), and the shard's table epoch."""

    transitions: Transitions
    keys: np.ndarray
    probability: np.ndarray
    weight: np.ndarray
    table_size: int
    table_epoch: int
    prioritized: bool


class ReplayClient(_Client):
    """A client of one replay shard (``buoy replay``).

    ``insert`` sends batches on one ``Insert`` stream and returns each batch's acknowledgement
    (its keys are ``first_key .. first_key + items``); a refused batch raises ``grpc.RpcError``
    with the server's reason (``INVALID_ARGUMENT``), and nothing of it is stored."""

    def __init__(self, address, token=None, token_file=None, tls_ca=None, timeout_s=30.0):
        super().__init__(address, token, token_file, tls_ca, timeout_s)
        self._stub = replay_pb2_grpc.ReplayStub(self._channel)

    def insert(self, batches: Transitions | Iterable[Transitions], policy_version=0, actor_id=0):
        """Inserts one batch or several (one stream); returns the acks, one per batch."""
        one = isinstance(batches, Transitions)
        msgs = [b.to_proto(policy_version, actor_id) for b in ([batches] if one else batches)]
        acks = list(self._stub.Insert(iter(msgs), metadata=self._metadata, timeout=self.timeout_s))
        if len(acks) != len(msgs):
            raise RuntimeError(f"{len(msgs)} batches sent, {len(acks)} acknowledged")
        return acks[0] if one else acks

    def sample(self, batch_size: int, num_batches: int = 1, timeout_ms: int = 0) -> list[Sample]:
        """``num_batches`` batches of ``batch_size`` rows (waiting for the rate limiter up to
        ``timeout_ms`` each; 0: the server's default)."""
        req = replay_pb2.SampleRequest(batch_size=batch_size, num_batches=num_batches,
                                       timeout_ms=timeout_ms)
        return [
            Sample(
                transitions=Transitions.from_proto(s.batch),
                keys=np.asarray(s.keys, dtype=np.uint64),
                probability=np.asarray(s.probability, dtype=np.float64),
                weight=np.asarray(s.weight, dtype=np.float32),
                table_size=s.table_size,
                table_epoch=s.table_epoch,
                prioritized=s.prioritized,
            )
            for s in self._stub.Sample(req, metadata=self._metadata, timeout=self.timeout_s)
        ]

    def update_priorities(self, keys, priorities, table_epoch: int = 0):
        req = replay_pb2.UpdatePrioritiesRequest(
            keys=np.asarray(keys, dtype=np.uint64).tolist(),
            priorities=np.asarray(priorities, dtype=np.float64).tolist(),
            table_epoch=table_epoch,
        )
        return self._stub.UpdatePriorities(req, metadata=self._metadata, timeout=self.timeout_s)

    def info(self) -> replay_pb2.InfoResponse:
        """The shard's size, capacity, obs_dim, sampler, counters and rate-limiter state."""
        return self._stub.Info(replay_pb2.InfoRequest(), metadata=self._metadata,
                               timeout=self.timeout_s)


# ---------------------------------------------------------------------------------------------
# Policy


def read_safetensors(data: bytes) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """Tensors (as NumPy float32 arrays) and metadata of safetensors bytes: little-endian F32,
    or F16 (what a learner with `learner.publish_dtype = "f16"` publishes), widened to F32."""
    if len(data) < 8:
        raise ValueError("safetensors: fewer than 8 bytes")
    (n,) = struct.unpack("<Q", data[:8])
    if 8 + n > len(data):
        raise ValueError(f"safetensors: a {n}-byte header in {len(data)} bytes")
    header = json.loads(data[8 : 8 + n])
    meta = header.pop("__metadata__", {}) or {}
    body = memoryview(data)[8 + n :]
    tensors = {}
    for name, spec in header.items():
        stored = {"F32": "<f4", "F16": "<f2"}.get(spec["dtype"])
        if stored is None:
            raise ValueError(f"safetensors: {name} is {spec['dtype']}, expected F32 or F16")
        start, end = spec["data_offsets"]
        if not 0 <= start <= end <= len(body):
            raise ValueError(f"safetensors: {name}'s data lies outside the file")
        arr = np.frombuffer(body[start:end], dtype=stored).astype(np.float32).reshape(spec["shape"])
        if not np.isfinite(arr).all():
            raise ValueError(f"safetensors: {name} holds a non-finite value")
        tensors[name] = arr
    return tensors, meta


class Policy:
    """A published policy network: ``input_scale``, then linear layers with ReLU between them
    (``policy.layers.{i}.weight`` ``[out, in]``, ``.bias``). Its head (the weights'
    ``policy_head`` metadata) says what the outputs are: ``categorical:<n>``, n logits over a
    discrete action set; ``gaussian:<d>``, the mean μ and scale ρ of a squashed Gaussian over
    d-dimensional commands. Weights without the key are the paper's five logits."""

    #: Bounds of log σ, as ``model/src/gaussian.rs`` maps ρ onto them.
    LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0

    def __init__(self, tensors: dict[str, np.ndarray], version: int = 0, updates: int = 0,
                 metadata: dict[str, str] | None = None):
        self.tensors = tensors
        self.version = version
        self.updates = updates
        self.metadata = metadata or {}
        try:
            self._scale = tensors["policy.input_scale"].astype(np.float32)
        except KeyError:
            raise ValueError("not a policy: no policy.input_scale tensor") from None
        self._layers = []
        i = 0
        while f"policy.layers.{i}.weight" in tensors:
            self._layers.append((tensors[f"policy.layers.{i}.weight"],
                                 tensors[f"policy.layers.{i}.bias"]))
            i += 1
        if not self._layers:
            raise ValueError("not a policy: no policy.layers.0.weight tensor")
        self.obs_dim = self._scale.shape[0]
        outputs = self._layers[-1][0].shape[0]
        kind, _, n = self.metadata.get("policy_head", f"categorical:{outputs}").partition(":")
        if kind not in ("categorical", "gaussian") or not n.isdigit():
            raise ValueError(f"unknown policy head {self.metadata['policy_head']!r}")
        #: ``"categorical"`` or ``"gaussian"``.
        self.head = kind
        #: Discrete actions (categorical) or command dimensions (gaussian).
        self.size = int(n)
        if outputs != (self.size if kind == "categorical" else 2 * self.size):
            raise ValueError(f"a {kind}:{n} head with {outputs} outputs")
        self.continuous = kind == "gaussian"

    @staticmethod
    def from_bytes(data: bytes, version: int = 0, updates: int = 0) -> "Policy":
        tensors, meta = read_safetensors(data)
        return Policy(tensors, version or int(meta.get("policy_version", 0)), updates, meta)

    @staticmethod
    def load(path: str) -> "Policy":
        """A saved policy file (a run's ``checkpoints/best/policy.safetensors``)."""
        with open(path, "rb") as f:
            return Policy.from_bytes(f.read())

    def logits(self, obs: np.ndarray) -> np.ndarray:
        """The network's outputs ``[n, k]`` (or ``[k]``) for policy inputs ``[n, obs_dim]`` (or
        ``[obs_dim]``): logits for a categorical head, ``[μ, ρ]`` for a Gaussian one."""
        x = np.asarray(obs, dtype=np.float32)
        if x.shape[-1] != self.obs_dim:
            raise ValueError(f"the policy takes {self.obs_dim} inputs, got {x.shape[-1]}")
        h = x * self._scale
        for i, (w, b) in enumerate(self._layers):
            h = h @ w.T + b
            if i + 1 < len(self._layers):
                h = np.maximum(h, 0.0)
        return h

    @staticmethod
    def _squash(u: np.ndarray) -> np.ndarray:
        """``u`` onto the open unit ball: tanh(‖u‖) u / ‖u‖ (u itself near 0)."""
        r = np.linalg.norm(u, axis=-1, keepdims=True)
        safe = np.where(r < 1e-3, 1.0, r)
        return u * np.where(r < 1e-3, 1.0 - r * r / 3.0, np.tanh(safe) / safe)

    def act(self, obs: np.ndarray, greedy: bool = True, rng: np.random.Generator | None = None):
        """Actions for ``obs``. Categorical: the most likely index, or one drawn from the
        softmax. Gaussian: the squashed mean, or a squashed draw; float32 commands ``[n, d]``
        (or ``[d]``), as the environment's ``Box`` takes them."""
        z = self.logits(obs).astype(np.float64)
        if self.continuous:
            d = self.size
            mu = z[..., :d]
            if not greedy:
                rng = rng or np.random.default_rng()
                rho = z[..., d:]
                log_std = self.LOG_STD_MIN + 0.5 * (self.LOG_STD_MAX - self.LOG_STD_MIN) * (
                    np.tanh(rho) + 1.0)
                mu = mu + np.exp(log_std) * rng.standard_normal(mu.shape)
            return self._squash(mu).astype(np.float32)
        if greedy:
            return z.argmax(axis=-1)
        rng = rng or np.random.default_rng()
        p = np.exp(z - z.max(axis=-1, keepdims=True))
        p /= p.sum(axis=-1, keepdims=True)
        u = rng.random(p.shape[:-1] + (1,))
        return np.minimum((p.cumsum(axis=-1) < u).sum(axis=-1), p.shape[-1] - 1)

    def state_dict(self):
        """The weights as a PyTorch ``state_dict`` (``torch`` must be installed): for an
        ``nn.Sequential`` of Linear and ReLU layers, the input multiplied by
        ``state_dict["policy.input_scale"]`` first."""
        import torch

        return {k: torch.from_numpy(v.copy()) for k, v in self.tensors.items()}


class PolicyClient(_Client):
    """A client of the learner's policy service (``buoy learner``)."""

    def __init__(self, address, token=None, token_file=None, tls_ca=None, timeout_s=30.0):
        super().__init__(address, token, token_file, tls_ca, timeout_s)
        self._stub = policy_pb2_grpc.PolicyStub(self._channel)

    def get(self, min_version: int = 0, timeout_ms: int = 0) -> Policy:
        """The newest policy, waiting up to ``timeout_ms`` for one at least ``min_version``."""
        w = self._stub.Get(policy_pb2.GetPolicyRequest(min_version=min_version,
                                                       timeout_ms=timeout_ms),
                           metadata=self._metadata, timeout=self.timeout_s)
        return Policy.from_bytes(w.safetensors, w.version, w.updates)

    def watch(self, after_version: int = 0) -> Iterator[Policy]:
        """Every policy published after ``after_version``, as the learner publishes them."""
        for w in self._stub.Watch(policy_pb2.WatchPolicyRequest(after_version=after_version),
                                  metadata=self._metadata):
            yield Policy.from_bytes(w.safetensors, w.version, w.updates)

    def report(self, actor_id: int, env_steps: int, policy_version: int, episodes=()):
        """Reports environment steps and finished episodes (dicts of ``EpisodeStats`` fields);
        the ack carries the learner's step total and whether it asks actors to stop."""
        req = policy_pb2.EpisodeReport(
            actor_id=actor_id, env_steps=env_steps, policy_version=policy_version,
            episodes=[policy_pb2.EpisodeStats(**e) for e in episodes],
        )
        return self._stub.ReportEpisodes(req, metadata=self._metadata, timeout=self.timeout_s)

    def status(self) -> policy_pb2.LearnerStatus:
        return self._stub.Status(policy_pb2.LearnerStatusRequest(), metadata=self._metadata,
                                 timeout=self.timeout_s)

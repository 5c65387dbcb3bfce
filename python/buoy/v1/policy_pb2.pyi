from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class PolicyWeights(_message.Message):
    __slots__ = ("version", "safetensors", "updates", "published_unix_us")
    VERSION_FIELD_NUMBER: _ClassVar[int]
    SAFETENSORS_FIELD_NUMBER: _ClassVar[int]
    UPDATES_FIELD_NUMBER: _ClassVar[int]
    PUBLISHED_UNIX_US_FIELD_NUMBER: _ClassVar[int]
    version: int
    safetensors: bytes
    updates: int
    published_unix_us: int
    def __init__(self, version: _Optional[int] = ..., safetensors: _Optional[bytes] = ..., updates: _Optional[int] = ..., published_unix_us: _Optional[int] = ...) -> None: ...

class GetPolicyRequest(_message.Message):
    __slots__ = ("min_version", "timeout_ms")
    MIN_VERSION_FIELD_NUMBER: _ClassVar[int]
    TIMEOUT_MS_FIELD_NUMBER: _ClassVar[int]
    min_version: int
    timeout_ms: int
    def __init__(self, min_version: _Optional[int] = ..., timeout_ms: _Optional[int] = ...) -> None: ...

class WatchPolicyRequest(_message.Message):
    __slots__ = ("after_version",)
    AFTER_VERSION_FIELD_NUMBER: _ClassVar[int]
    after_version: int
    def __init__(self, after_version: _Optional[int] = ...) -> None: ...

class EpisodeStats(_message.Message):
    __slots__ = ("policy_version", "episode_return", "tracking_error", "settled_error", "hit_rate", "steps", "return_base", "return_bonus", "return_rope")
    POLICY_VERSION_FIELD_NUMBER: _ClassVar[int]
    EPISODE_RETURN_FIELD_NUMBER: _ClassVar[int]
    TRACKING_ERROR_FIELD_NUMBER: _ClassVar[int]
    SETTLED_ERROR_FIELD_NUMBER: _ClassVar[int]
    HIT_RATE_FIELD_NUMBER: _ClassVar[int]
    STEPS_FIELD_NUMBER: _ClassVar[int]
    RETURN_BASE_FIELD_NUMBER: _ClassVar[int]
    RETURN_BONUS_FIELD_NUMBER: _ClassVar[int]
    RETURN_ROPE_FIELD_NUMBER: _ClassVar[int]
    policy_version: int
    episode_return: float
    tracking_error: float
    settled_error: float
    hit_rate: float
    steps: int
    return_base: float
    return_bonus: float
    return_rope: float
    def __init__(self, policy_version: _Optional[int] = ..., episode_return: _Optional[float] = ..., tracking_error: _Optional[float] = ..., settled_error: _Optional[float] = ..., hit_rate: _Optional[float] = ..., steps: _Optional[int] = ..., return_base: _Optional[float] = ..., return_bonus: _Optional[float] = ..., return_rope: _Optional[float] = ...) -> None: ...

class EpisodeReport(_message.Message):
    __slots__ = ("actor_id", "episodes", "env_steps", "policy_version", "adoption_latency_us")
    ACTOR_ID_FIELD_NUMBER: _ClassVar[int]
    EPISODES_FIELD_NUMBER: _ClassVar[int]
    ENV_STEPS_FIELD_NUMBER: _ClassVar[int]
    POLICY_VERSION_FIELD_NUMBER: _ClassVar[int]
    ADOPTION_LATENCY_US_FIELD_NUMBER: _ClassVar[int]
    actor_id: int
    episodes: _containers.RepeatedCompositeFieldContainer[EpisodeStats]
    env_steps: int
    policy_version: int
    adoption_latency_us: _containers.RepeatedScalarFieldContainer[int]
    def __init__(self, actor_id: _Optional[int] = ..., episodes: _Optional[_Iterable[_Union[EpisodeStats, _Mapping]]] = ..., env_steps: _Optional[int] = ..., policy_version: _Optional[int] = ..., adoption_latency_us: _Optional[_Iterable[int]] = ...) -> None: ...

class EpisodeReportAck(_message.Message):
    __slots__ = ("env_steps_total", "stop")
    ENV_STEPS_TOTAL_FIELD_NUMBER: _ClassVar[int]
    STOP_FIELD_NUMBER: _ClassVar[int]
    env_steps_total: int
    stop: bool
    def __init__(self, env_steps_total: _Optional[int] = ..., stop: _Optional[bool] = ...) -> None: ...

class LearnerStatusRequest(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class LearnerStatus(_message.Message):
    __slots__ = ("updates", "policy_version", "env_steps", "episodes", "alpha", "last_path1_error", "last_path2_error", "finished", "actors", "adoption_latency_p50_ms", "adoption_latency_p99_ms", "adoptions")
    UPDATES_FIELD_NUMBER: _ClassVar[int]
    POLICY_VERSION_FIELD_NUMBER: _ClassVar[int]
    ENV_STEPS_FIELD_NUMBER: _ClassVar[int]
    EPISODES_FIELD_NUMBER: _ClassVar[int]
    ALPHA_FIELD_NUMBER: _ClassVar[int]
    LAST_PATH1_ERROR_FIELD_NUMBER: _ClassVar[int]
    LAST_PATH2_ERROR_FIELD_NUMBER: _ClassVar[int]
    FINISHED_FIELD_NUMBER: _ClassVar[int]
    ACTORS_FIELD_NUMBER: _ClassVar[int]
    ADOPTION_LATENCY_P50_MS_FIELD_NUMBER: _ClassVar[int]
    ADOPTION_LATENCY_P99_MS_FIELD_NUMBER: _ClassVar[int]
    ADOPTIONS_FIELD_NUMBER: _ClassVar[int]
    updates: int
    policy_version: int
    env_steps: int
    episodes: int
    alpha: float
    last_path1_error: float
    last_path2_error: float
    finished: bool
    actors: _containers.RepeatedCompositeFieldContainer[ActorView]
    adoption_latency_p50_ms: float
    adoption_latency_p99_ms: float
    adoptions: int
    def __init__(self, updates: _Optional[int] = ..., policy_version: _Optional[int] = ..., env_steps: _Optional[int] = ..., episodes: _Optional[int] = ..., alpha: _Optional[float] = ..., last_path1_error: _Optional[float] = ..., last_path2_error: _Optional[float] = ..., finished: _Optional[bool] = ..., actors: _Optional[_Iterable[_Union[ActorView, _Mapping]]] = ..., adoption_latency_p50_ms: _Optional[float] = ..., adoption_latency_p99_ms: _Optional[float] = ..., adoptions: _Optional[int] = ...) -> None: ...

class ActorView(_message.Message):
    __slots__ = ("actor_id", "policy_version", "env_steps", "episodes", "last_report_ms_ago")
    ACTOR_ID_FIELD_NUMBER: _ClassVar[int]
    POLICY_VERSION_FIELD_NUMBER: _ClassVar[int]
    ENV_STEPS_FIELD_NUMBER: _ClassVar[int]
    EPISODES_FIELD_NUMBER: _ClassVar[int]
    LAST_REPORT_MS_AGO_FIELD_NUMBER: _ClassVar[int]
    actor_id: int
    policy_version: int
    env_steps: int
    episodes: int
    last_report_ms_ago: int
    def __init__(self, actor_id: _Optional[int] = ..., policy_version: _Optional[int] = ..., env_steps: _Optional[int] = ..., episodes: _Optional[int] = ..., last_report_ms_ago: _Optional[int] = ...) -> None: ...

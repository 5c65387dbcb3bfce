from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class TransitionBatch(_message.Message):
    __slots__ = ("obs_dim", "obs", "next_obs", "action", "reward", "terminated", "truncated", "policy_version", "actor_id", "steps", "action_dim", "continuous_action")
    OBS_DIM_FIELD_NUMBER: _ClassVar[int]
    OBS_FIELD_NUMBER: _ClassVar[int]
    NEXT_OBS_FIELD_NUMBER: _ClassVar[int]
    ACTION_FIELD_NUMBER: _ClassVar[int]
    REWARD_FIELD_NUMBER: _ClassVar[int]
    TERMINATED_FIELD_NUMBER: _ClassVar[int]
    TRUNCATED_FIELD_NUMBER: _ClassVar[int]
    POLICY_VERSION_FIELD_NUMBER: _ClassVar[int]
    ACTOR_ID_FIELD_NUMBER: _ClassVar[int]
    STEPS_FIELD_NUMBER: _ClassVar[int]
    ACTION_DIM_FIELD_NUMBER: _ClassVar[int]
    CONTINUOUS_ACTION_FIELD_NUMBER: _ClassVar[int]
    obs_dim: int
    obs: bytes
    next_obs: bytes
    action: _containers.RepeatedScalarFieldContainer[int]
    reward: _containers.RepeatedScalarFieldContainer[float]
    terminated: _containers.RepeatedScalarFieldContainer[bool]
    truncated: _containers.RepeatedScalarFieldContainer[bool]
    policy_version: int
    actor_id: int
    steps: _containers.RepeatedScalarFieldContainer[int]
    action_dim: int
    continuous_action: bytes
    def __init__(self, obs_dim: _Optional[int] = ..., obs: _Optional[bytes] = ..., next_obs: _Optional[bytes] = ..., action: _Optional[_Iterable[int]] = ..., reward: _Optional[_Iterable[float]] = ..., terminated: _Optional[_Iterable[bool]] = ..., truncated: _Optional[_Iterable[bool]] = ..., policy_version: _Optional[int] = ..., actor_id: _Optional[int] = ..., steps: _Optional[_Iterable[int]] = ..., action_dim: _Optional[int] = ..., continuous_action: _Optional[bytes] = ...) -> None: ...

class InsertAck(_message.Message):
    __slots__ = ("first_key", "items", "table_size")
    FIRST_KEY_FIELD_NUMBER: _ClassVar[int]
    ITEMS_FIELD_NUMBER: _ClassVar[int]
    TABLE_SIZE_FIELD_NUMBER: _ClassVar[int]
    first_key: int
    items: int
    table_size: int
    def __init__(self, first_key: _Optional[int] = ..., items: _Optional[int] = ..., table_size: _Optional[int] = ...) -> None: ...

class SampleRequest(_message.Message):
    __slots__ = ("batch_size", "num_batches", "timeout_ms")
    BATCH_SIZE_FIELD_NUMBER: _ClassVar[int]
    NUM_BATCHES_FIELD_NUMBER: _ClassVar[int]
    TIMEOUT_MS_FIELD_NUMBER: _ClassVar[int]
    batch_size: int
    num_batches: int
    timeout_ms: int
    def __init__(self, batch_size: _Optional[int] = ..., num_batches: _Optional[int] = ..., timeout_ms: _Optional[int] = ...) -> None: ...

class SampledBatch(_message.Message):
    __slots__ = ("batch", "keys", "probability", "weight", "table_size", "table_epoch", "prioritized")
    BATCH_FIELD_NUMBER: _ClassVar[int]
    KEYS_FIELD_NUMBER: _ClassVar[int]
    PROBABILITY_FIELD_NUMBER: _ClassVar[int]
    WEIGHT_FIELD_NUMBER: _ClassVar[int]
    TABLE_SIZE_FIELD_NUMBER: _ClassVar[int]
    TABLE_EPOCH_FIELD_NUMBER: _ClassVar[int]
    PRIORITIZED_FIELD_NUMBER: _ClassVar[int]
    batch: TransitionBatch
    keys: _containers.RepeatedScalarFieldContainer[int]
    probability: _containers.RepeatedScalarFieldContainer[float]
    weight: _containers.RepeatedScalarFieldContainer[float]
    table_size: int
    table_epoch: int
    prioritized: bool
    def __init__(self, batch: _Optional[_Union[TransitionBatch, _Mapping]] = ..., keys: _Optional[_Iterable[int]] = ..., probability: _Optional[_Iterable[float]] = ..., weight: _Optional[_Iterable[float]] = ..., table_size: _Optional[int] = ..., table_epoch: _Optional[int] = ..., prioritized: _Optional[bool] = ...) -> None: ...

class UpdatePrioritiesRequest(_message.Message):
    __slots__ = ("keys", "priorities", "table_epoch")
    KEYS_FIELD_NUMBER: _ClassVar[int]
    PRIORITIES_FIELD_NUMBER: _ClassVar[int]
    TABLE_EPOCH_FIELD_NUMBER: _ClassVar[int]
    keys: _containers.RepeatedScalarFieldContainer[int]
    priorities: _containers.RepeatedScalarFieldContainer[float]
    table_epoch: int
    def __init__(self, keys: _Optional[_Iterable[int]] = ..., priorities: _Optional[_Iterable[float]] = ..., table_epoch: _Optional[int] = ...) -> None: ...

class UpdatePrioritiesResponse(_message.Message):
    __slots__ = ("updated", "missing")
    UPDATED_FIELD_NUMBER: _ClassVar[int]
    MISSING_FIELD_NUMBER: _ClassVar[int]
    updated: int
    missing: int
    def __init__(self, updated: _Optional[int] = ..., missing: _Optional[int] = ...) -> None: ...

class InfoRequest(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class RateLimiterInfo(_message.Message):
    __slots__ = ("samples_per_insert", "min_size", "error_buffer", "can_insert", "can_sample", "insert_waits", "sample_waits", "timeouts", "diff")
    SAMPLES_PER_INSERT_FIELD_NUMBER: _ClassVar[int]
    MIN_SIZE_FIELD_NUMBER: _ClassVar[int]
    ERROR_BUFFER_FIELD_NUMBER: _ClassVar[int]
    CAN_INSERT_FIELD_NUMBER: _ClassVar[int]
    CAN_SAMPLE_FIELD_NUMBER: _ClassVar[int]
    INSERT_WAITS_FIELD_NUMBER: _ClassVar[int]
    SAMPLE_WAITS_FIELD_NUMBER: _ClassVar[int]
    TIMEOUTS_FIELD_NUMBER: _ClassVar[int]
    DIFF_FIELD_NUMBER: _ClassVar[int]
    samples_per_insert: float
    min_size: int
    error_buffer: float
    can_insert: bool
    can_sample: bool
    insert_waits: int
    sample_waits: int
    timeouts: int
    diff: float
    def __init__(self, samples_per_insert: _Optional[float] = ..., min_size: _Optional[int] = ..., error_buffer: _Optional[float] = ..., can_insert: _Optional[bool] = ..., can_sample: _Optional[bool] = ..., insert_waits: _Optional[int] = ..., sample_waits: _Optional[int] = ..., timeouts: _Optional[int] = ..., diff: _Optional[float] = ...) -> None: ...

class InfoResponse(_message.Message):
    __slots__ = ("size", "capacity", "obs_dim", "sampler", "inserted_total", "sampled_total", "removed_total", "rejected_batches", "rate_limiter", "next_key", "table_epoch", "action_dim", "num_actions")
    SIZE_FIELD_NUMBER: _ClassVar[int]
    CAPACITY_FIELD_NUMBER: _ClassVar[int]
    OBS_DIM_FIELD_NUMBER: _ClassVar[int]
    SAMPLER_FIELD_NUMBER: _ClassVar[int]
    INSERTED_TOTAL_FIELD_NUMBER: _ClassVar[int]
    SAMPLED_TOTAL_FIELD_NUMBER: _ClassVar[int]
    REMOVED_TOTAL_FIELD_NUMBER: _ClassVar[int]
    REJECTED_BATCHES_FIELD_NUMBER: _ClassVar[int]
    RATE_LIMITER_FIELD_NUMBER: _ClassVar[int]
    NEXT_KEY_FIELD_NUMBER: _ClassVar[int]
    TABLE_EPOCH_FIELD_NUMBER: _ClassVar[int]
    ACTION_DIM_FIELD_NUMBER: _ClassVar[int]
    NUM_ACTIONS_FIELD_NUMBER: _ClassVar[int]
    size: int
    capacity: int
    obs_dim: int
    sampler: str
    inserted_total: int
    sampled_total: int
    removed_total: int
    rejected_batches: int
    rate_limiter: RateLimiterInfo
    next_key: int
    table_epoch: int
    action_dim: int
    num_actions: int
    def __init__(self, size: _Optional[int] = ..., capacity: _Optional[int] = ..., obs_dim: _Optional[int] = ..., sampler: _Optional[str] = ..., inserted_total: _Optional[int] = ..., sampled_total: _Optional[int] = ..., removed_total: _Optional[int] = ..., rejected_batches: _Optional[int] = ..., rate_limiter: _Optional[_Union[RateLimiterInfo, _Mapping]] = ..., next_key: _Optional[int] = ..., table_epoch: _Optional[int] = ..., action_dim: _Optional[int] = ..., num_actions: _Optional[int] = ...) -> None: ...

class CheckpointRequest(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class CheckpointResponse(_message.Message):
    __slots__ = ("path", "items", "bytes")
    PATH_FIELD_NUMBER: _ClassVar[int]
    ITEMS_FIELD_NUMBER: _ClassVar[int]
    BYTES_FIELD_NUMBER: _ClassVar[int]
    path: str
    items: int
    bytes: int
    def __init__(self, path: _Optional[str] = ..., items: _Optional[int] = ..., bytes: _Optional[int] = ...) -> None: ...

from scgrasp.api.v1 import executor_pb2 as _executor_pb2
from scgrasp.api.v1 import types_pb2 as _types_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class CompletionMode(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    COMPLETION_DEFAULT: _ClassVar[CompletionMode]
    COMPLETION_ON: _ClassVar[CompletionMode]
    COMPLETION_OFF: _ClassVar[CompletionMode]
COMPLETION_DEFAULT: CompletionMode
COMPLETION_ON: CompletionMode
COMPLETION_OFF: CompletionMode

class PlanOptions(_message.Message):
    __slots__ = ("completion", "top_k", "cone_deg", "gripper", "num_hypotheses", "seed")
    COMPLETION_FIELD_NUMBER: _ClassVar[int]
    TOP_K_FIELD_NUMBER: _ClassVar[int]
    CONE_DEG_FIELD_NUMBER: _ClassVar[int]
    GRIPPER_FIELD_NUMBER: _ClassVar[int]
    NUM_HYPOTHESES_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    completion: CompletionMode
    top_k: int
    cone_deg: float
    gripper: str
    num_hypotheses: int
    seed: int
    def __init__(self, completion: _Optional[_Union[CompletionMode, str]] = ..., top_k: _Optional[int] = ..., cone_deg: _Optional[float] = ..., gripper: _Optional[str] = ..., num_hypotheses: _Optional[int] = ..., seed: _Optional[int] = ...) -> None: ...

class PlanRequest(_message.Message):
    __slots__ = ("frame", "prompt", "category", "options")
    FRAME_FIELD_NUMBER: _ClassVar[int]
    PROMPT_FIELD_NUMBER: _ClassVar[int]
    CATEGORY_FIELD_NUMBER: _ClassVar[int]
    OPTIONS_FIELD_NUMBER: _ClassVar[int]
    frame: _types_pb2.RGBDFrame
    prompt: str
    category: str
    options: PlanOptions
    def __init__(self, frame: _Optional[_Union[_types_pb2.RGBDFrame, _Mapping]] = ..., prompt: _Optional[str] = ..., category: _Optional[str] = ..., options: _Optional[_Union[PlanOptions, _Mapping]] = ...) -> None: ...

class PlanResponse(_message.Message):
    __slots__ = ("mask", "category", "category_confidence", "partial", "completed", "grasps", "in_cone", "timings")
    MASK_FIELD_NUMBER: _ClassVar[int]
    CATEGORY_FIELD_NUMBER: _ClassVar[int]
    CATEGORY_CONFIDENCE_FIELD_NUMBER: _ClassVar[int]
    PARTIAL_FIELD_NUMBER: _ClassVar[int]
    COMPLETED_FIELD_NUMBER: _ClassVar[int]
    GRASPS_FIELD_NUMBER: _ClassVar[int]
    IN_CONE_FIELD_NUMBER: _ClassVar[int]
    TIMINGS_FIELD_NUMBER: _ClassVar[int]
    mask: _types_pb2.Mask
    category: str
    category_confidence: float
    partial: _types_pb2.PointCloud
    completed: _types_pb2.Mesh
    grasps: _containers.RepeatedCompositeFieldContainer[_types_pb2.Grasp]
    in_cone: _containers.RepeatedScalarFieldContainer[bool]
    timings: _types_pb2.Timings
    def __init__(self, mask: _Optional[_Union[_types_pb2.Mask, _Mapping]] = ..., category: _Optional[str] = ..., category_confidence: _Optional[float] = ..., partial: _Optional[_Union[_types_pb2.PointCloud, _Mapping]] = ..., completed: _Optional[_Union[_types_pb2.Mesh, _Mapping]] = ..., grasps: _Optional[_Iterable[_Union[_types_pb2.Grasp, _Mapping]]] = ..., in_cone: _Optional[_Iterable[bool]] = ..., timings: _Optional[_Union[_types_pb2.Timings, _Mapping]] = ...) -> None: ...

class PickRequest(_message.Message):
    __slots__ = ("prompt", "category", "options", "keep_object", "no_fallback")
    PROMPT_FIELD_NUMBER: _ClassVar[int]
    CATEGORY_FIELD_NUMBER: _ClassVar[int]
    OPTIONS_FIELD_NUMBER: _ClassVar[int]
    KEEP_OBJECT_FIELD_NUMBER: _ClassVar[int]
    NO_FALLBACK_FIELD_NUMBER: _ClassVar[int]
    prompt: str
    category: str
    options: PlanOptions
    keep_object: bool
    no_fallback: bool
    def __init__(self, prompt: _Optional[str] = ..., category: _Optional[str] = ..., options: _Optional[_Union[PlanOptions, _Mapping]] = ..., keep_object: _Optional[bool] = ..., no_fallback: _Optional[bool] = ...) -> None: ...

class PickResponse(_message.Message):
    __slots__ = ("plan", "attempts", "success", "timings", "fallback_grasps", "fallback_attempts", "more_grasps", "more_attempts")
    PLAN_FIELD_NUMBER: _ClassVar[int]
    ATTEMPTS_FIELD_NUMBER: _ClassVar[int]
    SUCCESS_FIELD_NUMBER: _ClassVar[int]
    TIMINGS_FIELD_NUMBER: _ClassVar[int]
    FALLBACK_GRASPS_FIELD_NUMBER: _ClassVar[int]
    FALLBACK_ATTEMPTS_FIELD_NUMBER: _ClassVar[int]
    MORE_GRASPS_FIELD_NUMBER: _ClassVar[int]
    MORE_ATTEMPTS_FIELD_NUMBER: _ClassVar[int]
    plan: PlanResponse
    attempts: _containers.RepeatedCompositeFieldContainer[_executor_pb2.Attempt]
    success: bool
    timings: _types_pb2.Timings
    fallback_grasps: _containers.RepeatedCompositeFieldContainer[_types_pb2.Grasp]
    fallback_attempts: _containers.RepeatedCompositeFieldContainer[_executor_pb2.Attempt]
    more_grasps: _containers.RepeatedCompositeFieldContainer[_types_pb2.Grasp]
    more_attempts: _containers.RepeatedCompositeFieldContainer[_executor_pb2.Attempt]
    def __init__(self, plan: _Optional[_Union[PlanResponse, _Mapping]] = ..., attempts: _Optional[_Iterable[_Union[_executor_pb2.Attempt, _Mapping]]] = ..., success: _Optional[bool] = ..., timings: _Optional[_Union[_types_pb2.Timings, _Mapping]] = ..., fallback_grasps: _Optional[_Iterable[_Union[_types_pb2.Grasp, _Mapping]]] = ..., fallback_attempts: _Optional[_Iterable[_Union[_executor_pb2.Attempt, _Mapping]]] = ..., more_grasps: _Optional[_Iterable[_Union[_types_pb2.Grasp, _Mapping]]] = ..., more_attempts: _Optional[_Iterable[_Union[_executor_pb2.Attempt, _Mapping]]] = ...) -> None: ...

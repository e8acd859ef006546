from scgrasp.api.v1 import types_pb2 as _types_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class SegmentItem(_message.Message):
    __slots__ = ("frame", "prompts")
    FRAME_FIELD_NUMBER: _ClassVar[int]
    PROMPTS_FIELD_NUMBER: _ClassVar[int]
    frame: _types_pb2.RGBDFrame
    prompts: _containers.RepeatedScalarFieldContainer[str]
    def __init__(self, frame: _Optional[_Union[_types_pb2.RGBDFrame, _Mapping]] = ..., prompts: _Optional[_Iterable[str]] = ...) -> None: ...

class SegmentRequest(_message.Message):
    __slots__ = ("items", "max_instances", "with_point_cloud")
    ITEMS_FIELD_NUMBER: _ClassVar[int]
    MAX_INSTANCES_FIELD_NUMBER: _ClassVar[int]
    WITH_POINT_CLOUD_FIELD_NUMBER: _ClassVar[int]
    items: _containers.RepeatedCompositeFieldContainer[SegmentItem]
    max_instances: int
    with_point_cloud: bool
    def __init__(self, items: _Optional[_Iterable[_Union[SegmentItem, _Mapping]]] = ..., max_instances: _Optional[int] = ..., with_point_cloud: _Optional[bool] = ...) -> None: ...

class Instance(_message.Message):
    __slots__ = ("mask", "box", "score", "matched_phrase", "category", "category_confidence", "category_scores", "cloud", "shape_category_scores", "rim")
    class CategoryScoresEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    class ShapeCategoryScoresEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    MASK_FIELD_NUMBER: _ClassVar[int]
    BOX_FIELD_NUMBER: _ClassVar[int]
    SCORE_FIELD_NUMBER: _ClassVar[int]
    MATCHED_PHRASE_FIELD_NUMBER: _ClassVar[int]
    CATEGORY_FIELD_NUMBER: _ClassVar[int]
    CATEGORY_CONFIDENCE_FIELD_NUMBER: _ClassVar[int]
    CATEGORY_SCORES_FIELD_NUMBER: _ClassVar[int]
    CLOUD_FIELD_NUMBER: _ClassVar[int]
    SHAPE_CATEGORY_SCORES_FIELD_NUMBER: _ClassVar[int]
    RIM_FIELD_NUMBER: _ClassVar[int]
    mask: _types_pb2.Mask
    box: _types_pb2.Box2D
    score: float
    matched_phrase: str
    category: str
    category_confidence: float
    category_scores: _containers.ScalarMap[str, float]
    cloud: _types_pb2.PointCloud
    shape_category_scores: _containers.ScalarMap[str, float]
    rim: _types_pb2.PointCloud
    def __init__(self, mask: _Optional[_Union[_types_pb2.Mask, _Mapping]] = ..., box: _Optional[_Union[_types_pb2.Box2D, _Mapping]] = ..., score: _Optional[float] = ..., matched_phrase: _Optional[str] = ..., category: _Optional[str] = ..., category_confidence: _Optional[float] = ..., category_scores: _Optional[_Mapping[str, float]] = ..., cloud: _Optional[_Union[_types_pb2.PointCloud, _Mapping]] = ..., shape_category_scores: _Optional[_Mapping[str, float]] = ..., rim: _Optional[_Union[_types_pb2.PointCloud, _Mapping]] = ...) -> None: ...

class PromptResult(_message.Message):
    __slots__ = ("prompt", "instances", "error")
    PROMPT_FIELD_NUMBER: _ClassVar[int]
    INSTANCES_FIELD_NUMBER: _ClassVar[int]
    ERROR_FIELD_NUMBER: _ClassVar[int]
    prompt: str
    instances: _containers.RepeatedCompositeFieldContainer[Instance]
    error: _types_pb2.ItemError
    def __init__(self, prompt: _Optional[str] = ..., instances: _Optional[_Iterable[_Union[Instance, _Mapping]]] = ..., error: _Optional[_Union[_types_pb2.ItemError, _Mapping]] = ...) -> None: ...

class SegmentResult(_message.Message):
    __slots__ = ("prompts", "error", "timings")
    PROMPTS_FIELD_NUMBER: _ClassVar[int]
    ERROR_FIELD_NUMBER: _ClassVar[int]
    TIMINGS_FIELD_NUMBER: _ClassVar[int]
    prompts: _containers.RepeatedCompositeFieldContainer[PromptResult]
    error: _types_pb2.ItemError
    timings: _types_pb2.Timings
    def __init__(self, prompts: _Optional[_Iterable[_Union[PromptResult, _Mapping]]] = ..., error: _Optional[_Union[_types_pb2.ItemError, _Mapping]] = ..., timings: _Optional[_Union[_types_pb2.Timings, _Mapping]] = ...) -> None: ...

class SegmentResponse(_message.Message):
    __slots__ = ("results",)
    RESULTS_FIELD_NUMBER: _ClassVar[int]
    results: _containers.RepeatedCompositeFieldContainer[SegmentResult]
    def __init__(self, results: _Optional[_Iterable[_Union[SegmentResult, _Mapping]]] = ...) -> None: ...

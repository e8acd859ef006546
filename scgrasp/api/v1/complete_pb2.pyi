from scgrasp.api.v1 import types_pb2 as _types_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class CompleteItem(_message.Message):
    __slots__ = ("partial", "camera", "table", "num_hypotheses", "seed", "depth", "rim")
    PARTIAL_FIELD_NUMBER: _ClassVar[int]
    CAMERA_FIELD_NUMBER: _ClassVar[int]
    TABLE_FIELD_NUMBER: _ClassVar[int]
    NUM_HYPOTHESES_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    DEPTH_FIELD_NUMBER: _ClassVar[int]
    RIM_FIELD_NUMBER: _ClassVar[int]
    partial: _types_pb2.PointCloud
    camera: _types_pb2.Camera
    table: _types_pb2.Plane
    num_hypotheses: int
    seed: int
    depth: _types_pb2.Tensor
    rim: _types_pb2.PointCloud
    def __init__(self, partial: _Optional[_Union[_types_pb2.PointCloud, _Mapping]] = ..., camera: _Optional[_Union[_types_pb2.Camera, _Mapping]] = ..., table: _Optional[_Union[_types_pb2.Plane, _Mapping]] = ..., num_hypotheses: _Optional[int] = ..., seed: _Optional[int] = ..., depth: _Optional[_Union[_types_pb2.Tensor, _Mapping]] = ..., rim: _Optional[_Union[_types_pb2.PointCloud, _Mapping]] = ...) -> None: ...

class CompleteRequest(_message.Message):
    __slots__ = ("category", "items", "resolution")
    CATEGORY_FIELD_NUMBER: _ClassVar[int]
    ITEMS_FIELD_NUMBER: _ClassVar[int]
    RESOLUTION_FIELD_NUMBER: _ClassVar[int]
    category: str
    items: _containers.RepeatedCompositeFieldContainer[CompleteItem]
    resolution: int
    def __init__(self, category: _Optional[str] = ..., items: _Optional[_Iterable[_Union[CompleteItem, _Mapping]]] = ..., resolution: _Optional[int] = ...) -> None: ...

class Hypothesis(_message.Message):
    __slots__ = ("score", "surface_error_m", "free_space_violation", "chosen", "seen_empty_fraction", "score_is_bound")
    SCORE_FIELD_NUMBER: _ClassVar[int]
    SURFACE_ERROR_M_FIELD_NUMBER: _ClassVar[int]
    FREE_SPACE_VIOLATION_FIELD_NUMBER: _ClassVar[int]
    CHOSEN_FIELD_NUMBER: _ClassVar[int]
    SEEN_EMPTY_FRACTION_FIELD_NUMBER: _ClassVar[int]
    SCORE_IS_BOUND_FIELD_NUMBER: _ClassVar[int]
    score: float
    surface_error_m: float
    free_space_violation: float
    chosen: bool
    seen_empty_fraction: float
    score_is_bound: bool
    def __init__(self, score: _Optional[float] = ..., surface_error_m: _Optional[float] = ..., free_space_violation: _Optional[float] = ..., chosen: _Optional[bool] = ..., seen_empty_fraction: _Optional[float] = ..., score_is_bound: _Optional[bool] = ...) -> None: ...

class CompleteResult(_message.Message):
    __slots__ = ("mesh", "surface", "hypotheses", "object_to_world", "error", "timings")
    MESH_FIELD_NUMBER: _ClassVar[int]
    SURFACE_FIELD_NUMBER: _ClassVar[int]
    HYPOTHESES_FIELD_NUMBER: _ClassVar[int]
    OBJECT_TO_WORLD_FIELD_NUMBER: _ClassVar[int]
    ERROR_FIELD_NUMBER: _ClassVar[int]
    TIMINGS_FIELD_NUMBER: _ClassVar[int]
    mesh: _types_pb2.Mesh
    surface: _types_pb2.PointCloud
    hypotheses: _containers.RepeatedCompositeFieldContainer[Hypothesis]
    object_to_world: _types_pb2.Pose
    error: _types_pb2.ItemError
    timings: _types_pb2.Timings
    def __init__(self, mesh: _Optional[_Union[_types_pb2.Mesh, _Mapping]] = ..., surface: _Optional[_Union[_types_pb2.PointCloud, _Mapping]] = ..., hypotheses: _Optional[_Iterable[_Union[Hypothesis, _Mapping]]] = ..., object_to_world: _Optional[_Union[_types_pb2.Pose, _Mapping]] = ..., error: _Optional[_Union[_types_pb2.ItemError, _Mapping]] = ..., timings: _Optional[_Union[_types_pb2.Timings, _Mapping]] = ...) -> None: ...

class CompleteResponse(_message.Message):
    __slots__ = ("results",)
    RESULTS_FIELD_NUMBER: _ClassVar[int]
    results: _containers.RepeatedCompositeFieldContainer[CompleteResult]
    def __init__(self, results: _Optional[_Iterable[_Union[CompleteResult, _Mapping]]] = ...) -> None: ...

class ListCategoriesRequest(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class CategoryInfo(_message.Message):
    __slots__ = ("category", "checkpoint", "loaded", "metadata")
    class MetadataEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: str
        def __init__(self, key: _Optional[str] = ..., value: _Optional[str] = ...) -> None: ...
    CATEGORY_FIELD_NUMBER: _ClassVar[int]
    CHECKPOINT_FIELD_NUMBER: _ClassVar[int]
    LOADED_FIELD_NUMBER: _ClassVar[int]
    METADATA_FIELD_NUMBER: _ClassVar[int]
    category: str
    checkpoint: str
    loaded: bool
    metadata: _containers.ScalarMap[str, str]
    def __init__(self, category: _Optional[str] = ..., checkpoint: _Optional[str] = ..., loaded: _Optional[bool] = ..., metadata: _Optional[_Mapping[str, str]] = ...) -> None: ...

class ListCategoriesResponse(_message.Message):
    __slots__ = ("categories",)
    CATEGORIES_FIELD_NUMBER: _ClassVar[int]
    categories: _containers.RepeatedCompositeFieldContainer[CategoryInfo]
    def __init__(self, categories: _Optional[_Iterable[_Union[CategoryInfo, _Mapping]]] = ...) -> None: ...

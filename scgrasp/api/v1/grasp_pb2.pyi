from scgrasp.api.v1 import types_pb2 as _types_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class GenerateItem(_message.Message):
    __slots__ = ("object", "object_mesh", "scene", "table", "gripper", "max_grasps", "seed", "observed")
    OBJECT_FIELD_NUMBER: _ClassVar[int]
    OBJECT_MESH_FIELD_NUMBER: _ClassVar[int]
    SCENE_FIELD_NUMBER: _ClassVar[int]
    TABLE_FIELD_NUMBER: _ClassVar[int]
    GRIPPER_FIELD_NUMBER: _ClassVar[int]
    MAX_GRASPS_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    OBSERVED_FIELD_NUMBER: _ClassVar[int]
    object: _types_pb2.PointCloud
    object_mesh: _types_pb2.Mesh
    scene: _types_pb2.PointCloud
    table: _types_pb2.Plane
    gripper: str
    max_grasps: int
    seed: int
    observed: _types_pb2.PointCloud
    def __init__(self, object: _Optional[_Union[_types_pb2.PointCloud, _Mapping]] = ..., object_mesh: _Optional[_Union[_types_pb2.Mesh, _Mapping]] = ..., scene: _Optional[_Union[_types_pb2.PointCloud, _Mapping]] = ..., table: _Optional[_Union[_types_pb2.Plane, _Mapping]] = ..., gripper: _Optional[str] = ..., max_grasps: _Optional[int] = ..., seed: _Optional[int] = ..., observed: _Optional[_Union[_types_pb2.PointCloud, _Mapping]] = ...) -> None: ...

class GenerateRequest(_message.Message):
    __slots__ = ("items",)
    ITEMS_FIELD_NUMBER: _ClassVar[int]
    items: _containers.RepeatedCompositeFieldContainer[GenerateItem]
    def __init__(self, items: _Optional[_Iterable[_Union[GenerateItem, _Mapping]]] = ...) -> None: ...

class GenerateResult(_message.Message):
    __slots__ = ("grasps", "error", "timings")
    GRASPS_FIELD_NUMBER: _ClassVar[int]
    ERROR_FIELD_NUMBER: _ClassVar[int]
    TIMINGS_FIELD_NUMBER: _ClassVar[int]
    grasps: _containers.RepeatedCompositeFieldContainer[_types_pb2.Grasp]
    error: _types_pb2.ItemError
    timings: _types_pb2.Timings
    def __init__(self, grasps: _Optional[_Iterable[_Union[_types_pb2.Grasp, _Mapping]]] = ..., error: _Optional[_Union[_types_pb2.ItemError, _Mapping]] = ..., timings: _Optional[_Union[_types_pb2.Timings, _Mapping]] = ...) -> None: ...

class GenerateResponse(_message.Message):
    __slots__ = ("results",)
    RESULTS_FIELD_NUMBER: _ClassVar[int]
    results: _containers.RepeatedCompositeFieldContainer[GenerateResult]
    def __init__(self, results: _Optional[_Iterable[_Union[GenerateResult, _Mapping]]] = ...) -> None: ...

class ListGrippersRequest(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class GripperInfo(_message.Message):
    __slots__ = ("name", "max_width", "tcp_offset")
    NAME_FIELD_NUMBER: _ClassVar[int]
    MAX_WIDTH_FIELD_NUMBER: _ClassVar[int]
    TCP_OFFSET_FIELD_NUMBER: _ClassVar[int]
    name: str
    max_width: float
    tcp_offset: float
    def __init__(self, name: _Optional[str] = ..., max_width: _Optional[float] = ..., tcp_offset: _Optional[float] = ...) -> None: ...

class ListGrippersResponse(_message.Message):
    __slots__ = ("grippers",)
    GRIPPERS_FIELD_NUMBER: _ClassVar[int]
    grippers: _containers.RepeatedCompositeFieldContainer[GripperInfo]
    def __init__(self, grippers: _Optional[_Iterable[_Union[GripperInfo, _Mapping]]] = ...) -> None: ...

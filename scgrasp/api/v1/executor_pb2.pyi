from scgrasp.api.v1 import types_pb2 as _types_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class ClutterLevel(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    CLUTTER_UNSPECIFIED: _ClassVar[ClutterLevel]
    CLUTTER_EASY: _ClassVar[ClutterLevel]
    CLUTTER_NORMAL: _ClassVar[ClutterLevel]
    CLUTTER_HARD: _ClassVar[ClutterLevel]

class AttemptOutcome(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    OUTCOME_UNSPECIFIED: _ClassVar[AttemptOutcome]
    OUTCOME_NO_PLAN: _ClassVar[AttemptOutcome]
    OUTCOME_COLLISION: _ClassVar[AttemptOutcome]
    OUTCOME_GRASP_FAILED: _ClassVar[AttemptOutcome]
    OUTCOME_SUCCESS: _ClassVar[AttemptOutcome]
    OUTCOME_SKIPPED: _ClassVar[AttemptOutcome]
CLUTTER_UNSPECIFIED: ClutterLevel
CLUTTER_EASY: ClutterLevel
CLUTTER_NORMAL: ClutterLevel
CLUTTER_HARD: ClutterLevel
OUTCOME_UNSPECIFIED: AttemptOutcome
OUTCOME_NO_PLAN: AttemptOutcome
OUTCOME_COLLISION: AttemptOutcome
OUTCOME_GRASP_FAILED: AttemptOutcome
OUTCOME_SUCCESS: AttemptOutcome
OUTCOME_SKIPPED: AttemptOutcome

class ObjectSpec(_message.Message):
    __slots__ = ("category", "procedural_seed", "catalog_name", "inline", "variant")
    CATEGORY_FIELD_NUMBER: _ClassVar[int]
    PROCEDURAL_SEED_FIELD_NUMBER: _ClassVar[int]
    CATALOG_NAME_FIELD_NUMBER: _ClassVar[int]
    INLINE_FIELD_NUMBER: _ClassVar[int]
    VARIANT_FIELD_NUMBER: _ClassVar[int]
    category: str
    procedural_seed: int
    catalog_name: str
    inline: InlineObject
    variant: str
    def __init__(self, category: _Optional[str] = ..., procedural_seed: _Optional[int] = ..., catalog_name: _Optional[str] = ..., inline: _Optional[_Union[InlineObject, _Mapping]] = ..., variant: _Optional[str] = ...) -> None: ...

class InlineObject(_message.Message):
    __slots__ = ("mesh", "name", "label", "color_name", "rgba", "density", "friction")
    MESH_FIELD_NUMBER: _ClassVar[int]
    NAME_FIELD_NUMBER: _ClassVar[int]
    LABEL_FIELD_NUMBER: _ClassVar[int]
    COLOR_NAME_FIELD_NUMBER: _ClassVar[int]
    RGBA_FIELD_NUMBER: _ClassVar[int]
    DENSITY_FIELD_NUMBER: _ClassVar[int]
    FRICTION_FIELD_NUMBER: _ClassVar[int]
    mesh: _types_pb2.Mesh
    name: str
    label: str
    color_name: str
    rgba: _containers.RepeatedScalarFieldContainer[float]
    density: float
    friction: float
    def __init__(self, mesh: _Optional[_Union[_types_pb2.Mesh, _Mapping]] = ..., name: _Optional[str] = ..., label: _Optional[str] = ..., color_name: _Optional[str] = ..., rgba: _Optional[_Iterable[float]] = ..., density: _Optional[float] = ..., friction: _Optional[float] = ...) -> None: ...

class ResetRequest(_message.Message):
    __slots__ = ("seed", "layout", "clutter", "objects", "target_index", "target_category", "depth_noise", "num_objects")
    SEED_FIELD_NUMBER: _ClassVar[int]
    LAYOUT_FIELD_NUMBER: _ClassVar[int]
    CLUTTER_FIELD_NUMBER: _ClassVar[int]
    OBJECTS_FIELD_NUMBER: _ClassVar[int]
    TARGET_INDEX_FIELD_NUMBER: _ClassVar[int]
    TARGET_CATEGORY_FIELD_NUMBER: _ClassVar[int]
    DEPTH_NOISE_FIELD_NUMBER: _ClassVar[int]
    NUM_OBJECTS_FIELD_NUMBER: _ClassVar[int]
    seed: int
    layout: str
    clutter: ClutterLevel
    objects: _containers.RepeatedCompositeFieldContainer[ObjectSpec]
    target_index: int
    target_category: str
    depth_noise: bool
    num_objects: int
    def __init__(self, seed: _Optional[int] = ..., layout: _Optional[str] = ..., clutter: _Optional[_Union[ClutterLevel, str]] = ..., objects: _Optional[_Iterable[_Union[ObjectSpec, _Mapping]]] = ..., target_index: _Optional[int] = ..., target_category: _Optional[str] = ..., depth_noise: _Optional[bool] = ..., num_objects: _Optional[int] = ...) -> None: ...

class ObjectState(_message.Message):
    __slots__ = ("id", "name", "category", "label", "color_name", "pose", "mass_kg", "friction", "visible_fraction", "is_target", "segmentation_id", "removed")
    ID_FIELD_NUMBER: _ClassVar[int]
    NAME_FIELD_NUMBER: _ClassVar[int]
    CATEGORY_FIELD_NUMBER: _ClassVar[int]
    LABEL_FIELD_NUMBER: _ClassVar[int]
    COLOR_NAME_FIELD_NUMBER: _ClassVar[int]
    POSE_FIELD_NUMBER: _ClassVar[int]
    MASS_KG_FIELD_NUMBER: _ClassVar[int]
    FRICTION_FIELD_NUMBER: _ClassVar[int]
    VISIBLE_FRACTION_FIELD_NUMBER: _ClassVar[int]
    IS_TARGET_FIELD_NUMBER: _ClassVar[int]
    SEGMENTATION_ID_FIELD_NUMBER: _ClassVar[int]
    REMOVED_FIELD_NUMBER: _ClassVar[int]
    id: str
    name: str
    category: str
    label: str
    color_name: str
    pose: _types_pb2.Pose
    mass_kg: float
    friction: float
    visible_fraction: float
    is_target: bool
    segmentation_id: int
    removed: bool
    def __init__(self, id: _Optional[str] = ..., name: _Optional[str] = ..., category: _Optional[str] = ..., label: _Optional[str] = ..., color_name: _Optional[str] = ..., pose: _Optional[_Union[_types_pb2.Pose, _Mapping]] = ..., mass_kg: _Optional[float] = ..., friction: _Optional[float] = ..., visible_fraction: _Optional[float] = ..., is_target: _Optional[bool] = ..., segmentation_id: _Optional[int] = ..., removed: _Optional[bool] = ...) -> None: ...

class SceneDescription(_message.Message):
    __slots__ = ("seed", "layout", "clutter", "objects", "target_id", "physics", "settings")
    class PhysicsEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    class SettingsEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: str
        def __init__(self, key: _Optional[str] = ..., value: _Optional[str] = ...) -> None: ...
    SEED_FIELD_NUMBER: _ClassVar[int]
    LAYOUT_FIELD_NUMBER: _ClassVar[int]
    CLUTTER_FIELD_NUMBER: _ClassVar[int]
    OBJECTS_FIELD_NUMBER: _ClassVar[int]
    TARGET_ID_FIELD_NUMBER: _ClassVar[int]
    PHYSICS_FIELD_NUMBER: _ClassVar[int]
    SETTINGS_FIELD_NUMBER: _ClassVar[int]
    seed: int
    layout: str
    clutter: ClutterLevel
    objects: _containers.RepeatedCompositeFieldContainer[ObjectState]
    target_id: str
    physics: _containers.ScalarMap[str, float]
    settings: _containers.ScalarMap[str, str]
    def __init__(self, seed: _Optional[int] = ..., layout: _Optional[str] = ..., clutter: _Optional[_Union[ClutterLevel, str]] = ..., objects: _Optional[_Iterable[_Union[ObjectState, _Mapping]]] = ..., target_id: _Optional[str] = ..., physics: _Optional[_Mapping[str, float]] = ..., settings: _Optional[_Mapping[str, str]] = ...) -> None: ...

class ResetResponse(_message.Message):
    __slots__ = ("scene", "timings")
    SCENE_FIELD_NUMBER: _ClassVar[int]
    TIMINGS_FIELD_NUMBER: _ClassVar[int]
    scene: SceneDescription
    timings: _types_pb2.Timings
    def __init__(self, scene: _Optional[_Union[SceneDescription, _Mapping]] = ..., timings: _Optional[_Union[_types_pb2.Timings, _Mapping]] = ...) -> None: ...

class CaptureRequest(_message.Message):
    __slots__ = ("with_ground_truth", "depth_noise")
    WITH_GROUND_TRUTH_FIELD_NUMBER: _ClassVar[int]
    DEPTH_NOISE_FIELD_NUMBER: _ClassVar[int]
    with_ground_truth: bool
    depth_noise: bool
    def __init__(self, with_ground_truth: _Optional[bool] = ..., depth_noise: _Optional[bool] = ...) -> None: ...

class CaptureResponse(_message.Message):
    __slots__ = ("frame", "instance_mask", "objects", "timings")
    FRAME_FIELD_NUMBER: _ClassVar[int]
    INSTANCE_MASK_FIELD_NUMBER: _ClassVar[int]
    OBJECTS_FIELD_NUMBER: _ClassVar[int]
    TIMINGS_FIELD_NUMBER: _ClassVar[int]
    frame: _types_pb2.RGBDFrame
    instance_mask: _types_pb2.Tensor
    objects: _containers.RepeatedCompositeFieldContainer[ObjectState]
    timings: _types_pb2.Timings
    def __init__(self, frame: _Optional[_Union[_types_pb2.RGBDFrame, _Mapping]] = ..., instance_mask: _Optional[_Union[_types_pb2.Tensor, _Mapping]] = ..., objects: _Optional[_Iterable[_Union[ObjectState, _Mapping]]] = ..., timings: _Optional[_Union[_types_pb2.Timings, _Mapping]] = ...) -> None: ...

class ExecuteRequest(_message.Message):
    __slots__ = ("candidates", "target_id", "keep_object", "hold_s")
    CANDIDATES_FIELD_NUMBER: _ClassVar[int]
    TARGET_ID_FIELD_NUMBER: _ClassVar[int]
    KEEP_OBJECT_FIELD_NUMBER: _ClassVar[int]
    HOLD_S_FIELD_NUMBER: _ClassVar[int]
    candidates: _containers.RepeatedCompositeFieldContainer[_types_pb2.Grasp]
    target_id: str
    keep_object: bool
    hold_s: float
    def __init__(self, candidates: _Optional[_Iterable[_Union[_types_pb2.Grasp, _Mapping]]] = ..., target_id: _Optional[str] = ..., keep_object: _Optional[bool] = ..., hold_s: _Optional[float] = ...) -> None: ...

class Attempt(_message.Message):
    __slots__ = ("index", "outcome", "detail", "plan_s", "execute_s", "sim_s", "lifted_m", "final_width", "held_object_id")
    INDEX_FIELD_NUMBER: _ClassVar[int]
    OUTCOME_FIELD_NUMBER: _ClassVar[int]
    DETAIL_FIELD_NUMBER: _ClassVar[int]
    PLAN_S_FIELD_NUMBER: _ClassVar[int]
    EXECUTE_S_FIELD_NUMBER: _ClassVar[int]
    SIM_S_FIELD_NUMBER: _ClassVar[int]
    LIFTED_M_FIELD_NUMBER: _ClassVar[int]
    FINAL_WIDTH_FIELD_NUMBER: _ClassVar[int]
    HELD_OBJECT_ID_FIELD_NUMBER: _ClassVar[int]
    index: int
    outcome: AttemptOutcome
    detail: str
    plan_s: float
    execute_s: float
    sim_s: float
    lifted_m: float
    final_width: float
    held_object_id: str
    def __init__(self, index: _Optional[int] = ..., outcome: _Optional[_Union[AttemptOutcome, str]] = ..., detail: _Optional[str] = ..., plan_s: _Optional[float] = ..., execute_s: _Optional[float] = ..., sim_s: _Optional[float] = ..., lifted_m: _Optional[float] = ..., final_width: _Optional[float] = ..., held_object_id: _Optional[str] = ...) -> None: ...

class ExecuteResponse(_message.Message):
    __slots__ = ("attempts", "success", "executed_index", "scene", "timings")
    ATTEMPTS_FIELD_NUMBER: _ClassVar[int]
    SUCCESS_FIELD_NUMBER: _ClassVar[int]
    EXECUTED_INDEX_FIELD_NUMBER: _ClassVar[int]
    SCENE_FIELD_NUMBER: _ClassVar[int]
    TIMINGS_FIELD_NUMBER: _ClassVar[int]
    attempts: _containers.RepeatedCompositeFieldContainer[Attempt]
    success: bool
    executed_index: int
    scene: SceneDescription
    timings: _types_pb2.Timings
    def __init__(self, attempts: _Optional[_Iterable[_Union[Attempt, _Mapping]]] = ..., success: _Optional[bool] = ..., executed_index: _Optional[int] = ..., scene: _Optional[_Union[SceneDescription, _Mapping]] = ..., timings: _Optional[_Union[_types_pb2.Timings, _Mapping]] = ...) -> None: ...

class GroundTruthRequest(_message.Message):
    __slots__ = ("with_meshes",)
    WITH_MESHES_FIELD_NUMBER: _ClassVar[int]
    with_meshes: bool
    def __init__(self, with_meshes: _Optional[bool] = ...) -> None: ...

class ObjectMesh(_message.Message):
    __slots__ = ("id", "mesh")
    ID_FIELD_NUMBER: _ClassVar[int]
    MESH_FIELD_NUMBER: _ClassVar[int]
    id: str
    mesh: _types_pb2.Mesh
    def __init__(self, id: _Optional[str] = ..., mesh: _Optional[_Union[_types_pb2.Mesh, _Mapping]] = ...) -> None: ...

class GroundTruthResponse(_message.Message):
    __slots__ = ("scene", "meshes", "camera", "table")
    SCENE_FIELD_NUMBER: _ClassVar[int]
    MESHES_FIELD_NUMBER: _ClassVar[int]
    CAMERA_FIELD_NUMBER: _ClassVar[int]
    TABLE_FIELD_NUMBER: _ClassVar[int]
    scene: SceneDescription
    meshes: _containers.RepeatedCompositeFieldContainer[ObjectMesh]
    camera: _types_pb2.Camera
    table: _types_pb2.Plane
    def __init__(self, scene: _Optional[_Union[SceneDescription, _Mapping]] = ..., meshes: _Optional[_Iterable[_Union[ObjectMesh, _Mapping]]] = ..., camera: _Optional[_Union[_types_pb2.Camera, _Mapping]] = ..., table: _Optional[_Union[_types_pb2.Plane, _Mapping]] = ...) -> None: ...

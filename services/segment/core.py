"""The segment core (pure: numpy/scipy in, dataclasses out; no gRPC).

``Segmenter.segment(frame, prompts)`` runs the backend once per frame (class-agnostic instance
proposals with inferred categories) and grounds every prompt against the proposals
(``grounding.py``), so a frame with several prompts costs one segmentation.

Frames: ``scgrasp.types.RGBDFrame`` (OpenCV camera frame, ``camera_to_world`` extrinsics, depth
in metres, NaN = missing). Instance clouds are in the world frame (z up, the table top z = 0
when the extrinsics say so).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from scgrasp.errors import InvalidArgument
from scgrasp.geometry import RIM_FILL_PX, mask_rim_points
from scgrasp.objects.model import CATEGORIES
from scgrasp.types import RGBDFrame
from services.segment.backends import GeometricBackend, Proposal, SegmentBackend
from services.segment.grounding import Grounder, ParsedPrompt

#: Longest prompt accepted (characters); longer ones are an INVALID_ARGUMENT.
MAX_PROMPT_CHARS = 200
#: Most prompts per frame.
MAX_PROMPTS = 32
#: Most instances per prompt a request may ask for.
MAX_INSTANCES = 16


@dataclass(frozen=True)
class Instance:
    """One grounded instance.

    Attributes:
        mask: (H, W) bool pixel mask.
        box: (x0, y0, x1, y1) pixel box, half-open [x0, x1) x [y0, y1).
        score: how well it matches the prompt, [0, 1].
        matched_phrase: the words of the prompt that grounded it.
        category: inferred category, one of ``CATEGORIES`` (``fuse_category``).
        category_confidence: probability of ``category``.
        category_scores: {category: probability}, shape and prompt together.
        points: (N, 3) float32 world-frame partial cloud (masked depth, outliers removed).
        colors: (N, 3) uint8 colours of ``points``.
        shape_category_scores: {category: probability} from the shape classifier alone.
        rim: (M, 3) float32 world points of the mask's rim that the camera dropped, each at a
            neighbouring pixel's depth (``instance_rim``); not part of ``points``.
    """

    mask: np.ndarray
    box: tuple[int, int, int, int]
    score: float
    matched_phrase: str
    category: str
    category_confidence: float
    category_scores: dict[str, float]
    points: np.ndarray
    colors: np.ndarray
    shape_category_scores: dict[str, float]
    rim: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))


PROMPT_CATEGORY_PRIOR = 0.95  # a category the prompt names; the rest share what is left


def fuse_category(shape: dict[str, float], named: str | None) -> dict[str, float]:
    """P(category | shape, prompt) ∝ P(category | shape) · P(category | prompt).

    A prompt that names or implies a category ("soda can", "pringles", "mallet") is strong
    evidence: the user knows what they asked for. The shape overrides it only when it is all but
    certain (the named category under 1/95 of another's probability)."""
    if named is None or named not in CATEGORIES:
        return {c: float(shape.get(c, 0.0)) for c in CATEGORIES}
    rest = (1.0 - PROMPT_CATEGORY_PRIOR) / (len(CATEGORIES) - 1)
    w = {
        c: max(float(shape.get(c, 0.0)), 1e-6) * (PROMPT_CATEGORY_PRIOR if c == named else rest)
        for c in CATEGORIES
    }
    total = sum(w.values())
    return {c: v / total for c, v in w.items()}


@dataclass(frozen=True)
class PromptOutcome:
    """Instances for one prompt, best first; ``error`` (empty = none) says why there are none."""

    prompt: str
    instances: list[Instance]
    error: str = ""


@dataclass(frozen=True)
class FrameOutcome:
    """All prompts of one frame plus stage timings in seconds."""

    prompts: list[PromptOutcome]
    timings: dict[str, float] = field(default_factory=dict)


def validate_prompts(prompts: list[str], field_name: str) -> list[str]:
    """Stripped prompts; raises ``InvalidArgument`` naming ``field_name`` for an empty list, an
    empty prompt, too many prompts or one longer than ``MAX_PROMPT_CHARS``."""
    if not prompts:
        raise InvalidArgument(field_name, "at least one prompt is needed")
    if len(prompts) > MAX_PROMPTS:
        raise InvalidArgument(field_name, f"{len(prompts)} prompts exceed the limit {MAX_PROMPTS}")
    out = []
    for i, p in enumerate(prompts):
        if len(p) > MAX_PROMPT_CHARS:
            raise InvalidArgument(
                f"{field_name}[{i}]", f"{len(p)} characters exceed the limit {MAX_PROMPT_CHARS}"
            )
        s = " ".join(p.split())
        if not s:
            raise InvalidArgument(f"{field_name}[{i}]", "must not be empty")
        out.append(s)
    return out


def instance_rim(
    frame: RGBDFrame, mask: np.ndarray, points: np.ndarray, fill_px: float, near_m: float = 0.01
) -> np.ndarray:
    """(M, 3) float32 world points of the rim the camera dropped from an instance: its ``mask``'s
    pixels without depth within ``fill_px`` of one with it, each at the nearest such pixel's
    depth (``scgrasp.geometry.mask_rim_points``), kept only within ``near_m`` of the instance's
    ``points`` (a rim pixel next to an outlier the cloud dropped goes too). Only for the
    instances returned."""
    if fill_px <= 0 or len(points) == 0:
        return np.zeros((0, 3), np.float32)
    cam = frame.camera
    rim = mask_rim_points(frame.depth, mask, cam.intrinsics, cam.camera_to_world, fill_px)
    if len(rim) == 0:
        return np.zeros((0, 3), np.float32)
    from scipy.spatial import cKDTree

    near = cKDTree(points).query(rim, distance_upper_bound=near_m)[0]
    return rim[np.isfinite(near)].astype(np.float32)


class Segmenter:
    """Language-prompted instance segmentation of RGB-D frames.

    Args:
        backend: proposal backend (default ``GeometricBackend()``; a LangSAM backend fits the same
            ``SegmentBackend`` interface).
        grounder: prompt parser and scorer (default ``Grounder()``).
        min_score: instances scoring below this (without the kind factor of a kind word:
            ``GroundingScore.presence``) are not returned; a prompt with none left gets a
            NOT_FOUND-style ``error`` naming the best candidate's score. Chosen from the
            grounder's scores on 90 executor scenes (seeds 2,000,000+, normal / hard clutter;
            session 6): every object's prompt (434) found at 0.05 in 99.3 % (0.954 the right
            object), 11.6 % of 5,726 prompts for absent colour / category pairs accepted; at
            0.02: 99.5 % / 19.5 %; with the category probability tempered (``w_category`` 0.5,
            what would rescue half-hidden objects the shape classifier doubts): 99.5 % found
            but 44.6 % of absent prompts accepted (all with the classifier fitted on 300 scenes;
            session 7's, fitted on 1,200, is less sure of half-hidden objects: bench segment's
            absent prompts rejected 0.921 -> 0.911, grounding 0.977 -> 0.990). ``bench
            segment`` reports the rejection.
        rim_fill_px: each returned instance's ``rim``: its mask's pixels without depth within
            this many px of one with it (0: none).
    """

    def __init__(
        self,
        backend: SegmentBackend | None = None,
        grounder: Grounder | None = None,
        min_score: float = 0.05,
        rim_fill_px: float = RIM_FILL_PX,
    ) -> None:
        self.backend = backend or GeometricBackend()
        self.grounder = grounder or Grounder()
        self.min_score = min_score
        self.rim_fill_px = rim_fill_px

    def warm_up(self) -> None:
        """Load models and run one tiny frame so the first request is not slow."""
        self.backend.warm_up()
        self.grounder.parse("red bowl")

    def segment(
        self, frame: RGBDFrame, prompts: list[str], max_instances: int = 1, with_cloud: bool = True
    ) -> FrameOutcome:
        """Segment ``frame`` once and ground each prompt.

        Args:
            frame: the RGB-D frame (validated by ``scgrasp.convert.from_frame``).
            prompts: validated prompts (``validate_prompts``).
            max_instances: per prompt, best first (>= 1).
            with_cloud: fill ``Instance.points`` (else empty (0, 3) arrays).
        """
        t0 = time.perf_counter()
        parsed = [self.grounder.parse(p) for p in prompts]
        t1 = time.perf_counter()
        proposals = self.backend.propose(frame)
        t2 = time.perf_counter()
        results = [self._ground(frame, p, proposals, max_instances, with_cloud) for p in parsed]
        t3 = time.perf_counter()
        timings = {"parse": t1 - t0, "propose": t2 - t1, "ground": t3 - t2, "total": t3 - t0}
        timings.update({f"propose.{k}": v for k, v in getattr(proposals, "timings", {}).items()})
        return FrameOutcome(results, timings)

    def _ground(
        self,
        frame: RGBDFrame,
        parsed: ParsedPrompt,
        proposals,
        max_instances: int,
        with_cloud: bool,
    ) -> PromptOutcome:
        props: list[Proposal] = list(proposals)
        if not props:
            return PromptOutcome(parsed.text, [], "no object found on the table")
        scores = [self.grounder.score(parsed, p) for p in props]
        order = np.argsort([-s.score for s in scores], kind="stable")
        out = []
        for i in order:
            s, p = scores[int(i)], props[int(i)]
            if len(out) == max_instances:
                break
            if s.present < self.min_score:  # the kind word alone never drops an object
                continue
            fused = fuse_category(p.category_scores, parsed.category)
            cat = max(fused, key=fused.get)
            pts = p.points if with_cloud else np.zeros((0, 3), np.float32)
            cols = p.colors if with_cloud else np.zeros((0, 3), np.uint8)
            out.append(
                Instance(
                    p.mask,
                    p.box,
                    float(s.score),
                    s.phrase,
                    cat,
                    float(fused[cat]),
                    fused,
                    pts,
                    cols,
                    {c: float(p.category_scores.get(c, 0.0)) for c in CATEGORIES},
                    instance_rim(frame, p.mask, p.points, self.rim_fill_px)
                    if with_cloud
                    else np.zeros((0, 3), np.float32),
                )
            )
        if not out:
            best = max(s.present for s in scores)
            why = parsed.unknown_reason() or "no object matches"
            return PromptOutcome(
                parsed.text,
                [],
                f"NOT_FOUND: {why} (best score {best:.3f} < {self.min_score})",
            )
        return PromptOutcome(parsed.text, out)

"""Prompt grounding: a prompt -> colour, category and instance words -> a score per proposal.

Parsing is a small lexicon (no downloaded model): colour words (``COLOR_TABLE`` plus synonyms),
category words and synonyms ("soda can" -> can, "mallet" -> hammer, "water bottle" -> bottle),
instance words that imply a category and a size ("pringles" -> a tall can, "wooden block" -> a
small box, "cereal" -> a large box). Misspellings are matched with ``difflib`` (ratio >= 0.75);
words it cannot place are kept as ``unknown`` and never fail a prompt: the best proposal is still
returned, with a lower score, or none when nothing is left to match (NOT_FOUND with the reason).

Scoring a proposal: ``score = P(category) ** w_cat * colour_fit ** w_col * size_fit *
max(P(kind), kind_floor) ** w_kind``, each factor in [0, 1] and only the factors the prompt
names. The kind ("claw hammer", "glass bottle", ``KIND_WORDS``) comes from a small classifier of
the region's features over the families' labels (``LabelClassifier``); it orders the objects
the prompt fits, while a presence threshold tests the score without it
(``GroundingScore.presence``). Colours are compared in CIE Lab against each
reference re-lit at the shading factors a matte surface shows under the renderer's light
(``color_fit``), so a shadowed red is still red and not brown.
"""

from __future__ import annotations

import difflib
import re
from dataclasses import dataclass, field

import numpy as np

from scgrasp.objects.model import CATEGORIES

#: Colour words -> sRGB albedo in [0, 1], in step with ``scgrasp.objects.fam_common.PALETTE``.
COLOR_TABLE: dict[str, tuple[float, float, float]] = {
    "red": (0.80, 0.08, 0.08),
    "dark red": (0.50, 0.05, 0.07),
    "orange": (0.95, 0.50, 0.08),
    "yellow": (0.95, 0.85, 0.12),
    "gold": (0.83, 0.68, 0.21),
    "green": (0.12, 0.55, 0.18),
    "light green": (0.55, 0.80, 0.30),
    "blue": (0.10, 0.32, 0.82),
    "light blue": (0.50, 0.72, 0.92),
    "navy blue": (0.05, 0.10, 0.35),
    "purple": (0.48, 0.18, 0.60),
    "pink": (0.95, 0.50, 0.70),
    "brown": (0.50, 0.30, 0.14),
    "beige": (0.86, 0.76, 0.56),
    "white": (0.93, 0.93, 0.90),
    "grey": (0.50, 0.50, 0.52),
    "black": (0.08, 0.08, 0.09),
    "silver": (0.76, 0.76, 0.80),
    "clear": (0.85, 0.92, 0.95),
}
#: A prompt colour word also accepts these table entries (the families name dark red "red").
COLOR_ALIASES: dict[str, tuple[str, ...]] = {
    "red": ("red", "dark red"),
    "green": ("green", "light green"),
    "blue": ("blue", "light blue"),
    "grey": ("grey", "silver"),
    "silver": ("silver", "grey"),
    "white": ("white", "clear"),
    "clear": ("clear", "white", "light blue"),
    "beige": ("beige",),
    "brown": ("brown", "dark red"),
}
#: Other words people type for a colour -> a ``COLOR_TABLE`` word.
COLOR_SYNONYMS: dict[str, str] = {
    "gray": "grey",
    "navy": "navy blue",
    "dark blue": "navy blue",
    "violet": "purple",
    "magenta": "pink",
    "tan": "beige",
    "cream": "beige",
    "transparent": "clear",
    "metallic": "silver",
    "crimson": "red",
    "scarlet": "red",
    "maroon": "dark red",
    "lime": "light green",
    "golden": "gold",
    "sky blue": "light blue",
    "dark green": "green",
    "light grey": "silver",
    "light gray": "silver",
}

#: Category words and synonyms -> category.
CATEGORY_WORDS: dict[str, str] = {
    "apple": "apple",
    "fruit": "apple",
    "bottle": "bottle",
    "water bottle": "bottle",
    "glass bottle": "bottle",
    "flask": "bottle",
    "jug": "bottle",
    "wine bottle": "bottle",
    "beer bottle": "bottle",
    "bowl": "bowl",
    "dish": "bowl",
    "basin": "bowl",
    "box": "box",
    "block": "box",
    "cube": "box",
    "carton": "box",
    "package": "box",
    "cereal box": "box",
    "juice carton": "box",
    "brick": "box",
    "crate": "box",
    "can": "can",
    "tin": "can",
    "tin can": "can",
    "soda can": "can",
    "soup can": "can",
    "cylinder": "can",
    "canister": "can",
    "tube": "can",
    "hammer": "hammer",
    "mallet": "hammer",
    "claw hammer": "hammer",
    "club hammer": "hammer",
    "ball-peen hammer": "hammer",
    "ball peen hammer": "hammer",
    "sledgehammer": "hammer",
    "tool": "hammer",
}


@dataclass(frozen=True)
class SizePrior:
    """What an instance word says about size: ranges in metres (None = any).

    Attributes:
        height: (lo, hi) of the top above the table.
        major: (lo, hi) of the footprint's longer extent.
    """

    height: tuple[float, float] | None = None
    major: tuple[float, float] | None = None


#: Instance / product words -> (implied category, size prior).
INSTANCE_WORDS: dict[str, tuple[str, SizePrior]] = {
    "pringles": ("can", SizePrior(height=(0.17, 0.30))),
    "pringle": ("can", SizePrior(height=(0.17, 0.30))),
    "chips": ("can", SizePrior(height=(0.17, 0.30))),
    "soda": ("can", SizePrior(height=(0.09, 0.15))),
    "coke": ("can", SizePrior(height=(0.09, 0.15))),
    "cola": ("can", SizePrior(height=(0.09, 0.15))),
    "beer": ("can", None),
    "soup": ("can", SizePrior(height=(0.06, 0.13))),
    "energy": ("can", SizePrior(height=(0.12, 0.19))),
    "wooden": ("box", SizePrior(height=(0.02, 0.095), major=(0.02, 0.12))),
    "wood": ("box", SizePrior(height=(0.02, 0.095), major=(0.02, 0.12))),
    "toy": ("box", SizePrior(height=(0.02, 0.095), major=(0.02, 0.12))),
    "cereal": ("box", SizePrior(height=(0.15, 0.32))),
    "juice": ("box", None),
    "milk": ("box", None),
    "water": ("bottle", None),
    "wine": ("bottle", None),
    "mallet": ("hammer", None),
    "claw": ("hammer", None),
    "peen": ("hammer", None),
    "granny": ("apple", None),
    "fuji": ("apple", None),
}
#: Words that name a kind of object within its category -> the procedural families' label of
#: that kind (``LabelClassifier``). Plain category words ("bottle", "hammer", "box") name no kind.
KIND_WORDS: dict[str, str] = {
    "claw hammer": "claw hammer",
    "claw": "claw hammer",
    "ball-peen hammer": "ball-peen hammer",
    "ball peen hammer": "ball-peen hammer",
    "peen": "ball-peen hammer",
    "club hammer": "club hammer",
    "sledgehammer": "club hammer",
    "mallet": "mallet",
    "glass bottle": "glass bottle",
    "wine bottle": "glass bottle",
    "beer bottle": "glass bottle",
    "wine": "glass bottle",
    "water bottle": "water bottle",
    "water": "water bottle",
    "soda can": "soda can",
    "soda": "soda can",
    "coke": "soda can",
    "cola": "soda can",
    "energy": "energy drink can",
    "soup can": "soup can",
    "soup": "soup can",
    "pringles": "pringles can",
    "pringle": "pringles can",
    "chips": "pringles can",
    "cereal box": "cereal box",
    "cereal": "cereal box",
    "juice carton": "juice carton",
    "juice": "juice carton",
    "milk": "juice carton",
    "wooden": "wooden block",
    "wood": "wooden block",
    "toy": "wooden block",
}
#: Words that carry no meaning for grounding.
STOP_WORDS: frozenset[str] = frozenset(
    {
        "the",
        "a",
        "an",
        "of",
        "on",
        "in",
        "with",
        "and",
        "please",
        "pick",
        "grab",
        "up",
        "that",
        "this",
        "object",
        "thing",
        "item",
        "one",
        "me",
        "to",
        "colored",
        "coloured",
        "big",
        "small",
        "large",
        "little",
        "tall",
        "short",
        "empty",
        "full",
        "plastic",
        "metal",
        "ceramic",
        "cardboard",
        "dark",
        "light",
    }
)


def srgb_to_lab(rgb: np.ndarray) -> np.ndarray:
    """CIE Lab (D65) of sRGB colours.

    Args:
        rgb: (..., 3) uint8 in [0, 255] or float in [0, 1].

    Returns:
        (..., 3) float32 Lab: L in [0, 100], a and b roughly in [-110, 110].
    """
    c = np.asarray(rgb)
    c = c.astype(np.float32) / 255.0 if c.dtype == np.uint8 else c.astype(np.float32)
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return linear_to_lab(lin)


def linear_to_lab(lin: np.ndarray) -> np.ndarray:
    m = np.array(
        [
            [0.4124 / 0.95047, 0.3576 / 0.95047, 0.1805 / 0.95047],
            [0.2126, 0.7152, 0.0722],
            [0.0193 / 1.08883, 0.1192 / 1.08883, 0.9505 / 1.08883],
        ],
        dtype=np.float32,
    )
    xyz = lin.astype(np.float32) @ m.T
    f = np.where(xyz > 0.008856, np.cbrt(xyz), 7.787 * xyz + 16.0 / 116.0)
    lab = np.empty_like(f)
    lab[..., 0] = 116.0 * f[..., 1] - 16.0
    lab[..., 1] = 500.0 * (f[..., 0] - f[..., 1])
    lab[..., 2] = 200.0 * (f[..., 1] - f[..., 2])
    return lab


def shaded_references(
    shades: tuple[float, ...] = (0.22, 0.3, 0.4, 0.5, 0.6, 0.72, 0.85, 1.0),
) -> tuple[tuple[str, ...], np.ndarray, np.ndarray]:
    """Each ``COLOR_TABLE`` colour re-lit by diffuse shading factors (linear RGB scale).

    Returns:
        (names, (K, S, 3) Lab, (S,) shading prior cost), K colours, S shades.
    """
    names = tuple(COLOR_TABLE)
    srgb = np.array([COLOR_TABLE[n] for n in names], dtype=np.float32)
    lin = np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4)
    s = np.asarray(shades, dtype=np.float32)
    labs = linear_to_lab(lin[:, None, :] * s[None, :, None])
    prior = ((np.log(s) - np.log(0.55)) / 0.55) ** 2
    return names, labs, prior


def color_fits(lab: np.ndarray, refs=None, sigma: float = 10.0) -> dict[str, float]:
    """How well a colour fits each ``COLOR_TABLE`` word, in (0, 1].

    Args:
        lab: (3,) Lab (a region's median colour).
        refs: ``shaded_references()`` output (computed when None).
        sigma: Lab units at which the fit falls to exp(-1/2).

    Returns:
        {name: exp(-min_s (d_s^2 / (2 sigma^2) + prior_s / 2))}, d_s the Lab distance (lightness
        at half weight) to the reference at shading s.
    """
    names, labs, prior = refs or shaded_references()
    d = np.asarray(lab, np.float32)[None, None, :] - labs
    d2 = (0.6 * d[..., 0]) ** 2 + d[..., 1] ** 2 + d[..., 2] ** 2
    cost = d2 / (2 * sigma**2) + 0.5 * prior[None, :]
    best = cost.min(axis=1)
    return {n: float(np.exp(-c)) for n, c in zip(names, best, strict=True)}


@dataclass(frozen=True)
class ParsedPrompt:
    """A prompt split into what grounding uses.

    Attributes:
        text: the prompt (whitespace normalised).
        colors: colour words found (``COLOR_TABLE`` keys).
        category: the category named or implied (None: none).
        category_phrase: the words that named it.
        size: the instance words' size prior (None: none).
        instance_words: instance words found ("pringles", "wooden", ...).
        unknown: words the lexicon could not place.
        kind: the kind of object named ("claw hammer", "glass bottle": ``KIND_WORDS``), or None.
    """

    text: str
    colors: tuple[str, ...] = ()
    category: str | None = None
    category_phrase: str = ""
    size: SizePrior | None = None
    instance_words: tuple[str, ...] = ()
    unknown: tuple[str, ...] = ()
    kind: str | None = None

    @property
    def phrase(self) -> str:
        """The words that grounded it: colours, instance words and the category phrase."""
        words = [*self.colors, *self.instance_words]
        if self.category_phrase and self.category_phrase not in words:
            words.append(self.category_phrase)
        return " ".join(dict.fromkeys(" ".join(words).split()))

    def unknown_reason(self) -> str:
        """Why nothing may match ('' when the prompt was fully understood)."""
        if not self.colors and self.category is None:
            return f"no colour or object word understood in {self.text!r}"
        if self.unknown:
            return f"words not understood: {', '.join(self.unknown)}"
        return ""


@dataclass(frozen=True)
class GroundingScore:
    """A proposal's match to a prompt: ``score`` in [0, 1] (what orders the proposals) and the
    phrase that drove it, with the factors (``parts``) for debugging. ``presence``: the score
    without the kind factor, what a threshold tests (a kind word reorders the objects the prompt
    fits; it does not decide whether one is there); None = ``score``."""

    score: float
    phrase: str
    parts: dict[str, float] = field(default_factory=dict)
    presence: float | None = None

    @property
    def present(self) -> float:
        """The score a presence threshold compares (``presence``, else ``score``)."""
        return self.score if self.presence is None else self.presence


def _size_fit(value: float, rng: tuple[float, float], soft: float = 0.25) -> float:
    lo, hi = rng
    if lo <= value <= hi:
        return 1.0
    d = (lo - value) / max(lo, 1e-3) if value < lo else (value - hi) / max(hi, 1e-3)
    return float(np.exp(-0.5 * (d / soft) ** 2))


class Grounder:
    """Parses prompts and scores proposals against them (module docstring).

    Args:
        w_category: exponent of the category probability.
        w_color: exponent of the colour fit.
        unknown_penalty: factor per unknown word (they may mean something the lexicon lacks).
        kinds: P(kind | region, category) for prompts that name a kind ("claw hammer"): a
            ``LabelClassifier``; None = the committed ``label_model.pt`` when present; False =
            kind words only imply their category.
        w_kind: exponent of the kind probability.
        kind_floor: the kind probability counts at least this much: a kind word reorders the
            objects the prompt fits (the named kind first) but does not veto one (a claw hammer
            is still found for "mallet" when it is the only hammer; the classifier knows the
            procedural families' kinds, not every real one).
    """

    def __init__(
        self,
        w_category: float = 1.0,
        w_color: float = 1.0,
        unknown_penalty: float = 0.7,
        kinds=None,
        w_kind: float = 0.5,
        kind_floor: float = 0.1,
    ) -> None:
        self.w_category = w_category
        self.w_color = w_color
        self.unknown_penalty = unknown_penalty
        if kinds is None:
            from services.segment.category_model import load_labels

            kinds = load_labels()
        self.kinds = kinds or None
        self.w_kind = w_kind
        self.kind_floor = kind_floor
        self._refs = shaded_references()
        self._vocab = sorted(
            {*COLOR_TABLE, *COLOR_SYNONYMS, *CATEGORY_WORDS, *INSTANCE_WORDS},
            key=len,
            reverse=True,
        )

    def parse(self, prompt: str) -> ParsedPrompt:
        """Split ``prompt`` into colours, category and instance words (never raises)."""
        text = " ".join(prompt.split())
        words = [w for w in re.split(r"[^a-z0-9\-]+", text.lower()) if w]
        words = [_singular(w) for w in words]
        colors: list[str] = []
        category, cat_phrase, size = None, "", None
        inst: list[str] = []
        unknown: list[str] = []
        i = 0
        while i < len(words):
            matched = False
            for n in (3, 2, 1):  # longest phrase first
                if i + n > len(words):
                    continue
                ph = " ".join(words[i : i + n])
                kind = self._kind(ph)
                if kind is None and n == 1 and ph not in STOP_WORDS and len(ph) > 2:
                    near = difflib.get_close_matches(ph, self._vocab, n=1, cutoff=0.75)
                    if near:
                        ph = near[0]
                        kind = self._kind(ph)
                if kind is None:
                    continue
                if kind == "color":
                    colors.append(COLOR_SYNONYMS.get(ph, ph))
                elif kind == "category":
                    category, cat_phrase = CATEGORY_WORDS[ph], ph
                    if ph in INSTANCE_WORDS:  # "mallet"
                        inst.append(ph)
                else:
                    cat, prior = INSTANCE_WORDS[ph]
                    inst.append(ph)
                    size = size or prior
                    if category is None:
                        category = cat
                i += n
                matched = True
                break
            if not matched:
                if words[i] not in STOP_WORDS:
                    unknown.append(words[i])
                i += 1
        kind = next((KIND_WORDS[w] for w in (cat_phrase, *inst) if w in KIND_WORDS), None)
        return ParsedPrompt(
            text,
            tuple(dict.fromkeys(colors)),
            category,
            cat_phrase,
            size,
            tuple(inst),
            tuple(unknown),
            kind,
        )

    @staticmethod
    def _kind(ph: str) -> str | None:
        # a category phrase wins over an instance word ("water bottle", "soda can")
        if ph in CATEGORY_WORDS:
            return "category"
        if ph in COLOR_TABLE or ph in COLOR_SYNONYMS:
            return "color"
        if ph in INSTANCE_WORDS:
            return "instance"
        return None

    def score(self, parsed: ParsedPrompt, proposal) -> GroundingScore:
        """Score a backend ``Proposal`` against a parsed prompt, in [0, 1]."""
        if parsed.text in getattr(proposal, "text_scores", {}):
            return GroundingScore(float(proposal.text_scores[parsed.text]), parsed.text)
        parts: dict[str, float] = {}
        s = 1.0
        if parsed.category is not None:
            pc = float(proposal.category_scores.get(parsed.category, 0.0))
            parts["category"] = pc
            s *= max(pc, 1e-4) ** self.w_category
        if parsed.colors:
            fit = 1.0
            for c in parsed.colors:
                names = COLOR_ALIASES.get(c, (c,))
                best = 0.0
                for lab in proposal.lab_parts:
                    fits = color_fits(lab, self._refs)
                    best = max(best, max(fits[n] for n in names))
                fit = min(fit, best)
            parts["color"] = fit
            s *= max(fit, 1e-4) ** self.w_color
        kind = 1.0
        if parsed.kind is not None and parsed.category is not None and self.kinds is not None:
            pk = self.kinds.predict(proposal.features, parsed.category).get(parsed.kind)
            if pk is not None:  # a kind the model knows
                parts["kind"] = pk
                kind = max(pk, self.kind_floor) ** self.w_kind
        if parsed.size is not None:
            f = 1.0
            if parsed.size.height is not None:
                f *= _size_fit(float(proposal.height), parsed.size.height)
            if parsed.size.major is not None:
                f *= _size_fit(float(proposal.extent[0]), parsed.size.major)
            parts["size"] = f
            s *= max(f, 1e-3)
        if parsed.category is None and not parsed.colors:
            s *= 0.05  # nothing understood: any object, at a low score
        s *= self.unknown_penalty ** len(parsed.unknown)
        presence = float(np.clip(s, 0.0, 1.0))
        return GroundingScore(
            float(np.clip(s * kind, 0.0, 1.0)), parsed.phrase or parsed.text, parts, presence
        )


def _singular(w: str) -> str:
    if w in ("glass", "pringles", "chips", "ss") or len(w) <= 3:
        return w
    if w.endswith("es") and w[:-2] in CATEGORY_WORDS:
        return w[:-2]
    if w.endswith("s") and w[:-1] in CATEGORY_WORDS:
        return w[:-1]
    return w


__all__ = [
    "CATEGORIES",
    "COLOR_TABLE",
    "KIND_WORDS",
    "Grounder",
    "GroundingScore",
    "ParsedPrompt",
    "color_fits",
    "srgb_to_lab",
]

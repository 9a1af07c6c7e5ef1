"""The ``mdetr`` Grounder: image + instruction → target and base boxes.

Input checks (before the network): an RGB image whose three channels are identical everywhere
is refused as grayscale (colours are referents; :class:`ImageRefused`); an image of another
size is resized to the network input when its aspect ratio matches (within
``aspect_tolerance``), else refused. Output rules: a role whose best score is below
``min_score`` → :class:`NothingGrounded` (never a random box); a second candidate box for the
same role (IoU ≤ 0.5 with the best) scoring at least ``ambiguity_ratio`` × the best (and ≥
``min_score``) → :class:`AmbiguousReference` with the candidates (pixel boxes, scores). The
instruction is read first by the learned instruction reader (:mod:`cell.core.reader`): the action,
the target and base references and what they name. Anything that is no assembly request (a
question, a remark, an unsupported action, nonsense) is refused there
(:class:`~cell.core.reader.NotAnInstruction`). The network grounds the reading written in its
training vocabulary (:func:`cell.core.reader.canonical.canonical_instruction`: "stick the lemon pin
in the navy socket" is grounded as "insert the yellow peg into the blue block with the hole"),
whose two phrases are whole mentions chosen by the role tagger and the phrasing's cue
(:mod:`cell.plugins.grounding.mdetr.spans`). The result carries the operator's
own words: each phrase and span is the reference as the reader found it in the instruction, and
the action is the reader's.
With a depth image, a candidate must also fit the size of the block type its phrase names
(measured from depth) to satisfy its role, and lie on the side of the anchor its phrase's
spatial relation names; the chosen boxes are tightened around the blocks they cover (:func:`cell.core.depth.segment.refine_box`);
scores and decisions are unchanged.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any, ClassVar

import cv2
import numpy as np
import structlog

from cell.core.data import GroundedPhrase, GroundingResult, Observation
from cell.core.errors import AmbiguousReference, ConfigError, GroundingError, InstructionError, NothingGrounded
from cell.core.reader.canonical import canonical_instruction
from cell.core.reader.loose import loose_noun
from cell.core.reader.place_after import place_after
from cell.core.stages import Grounder, StageContext
from cell.plugins.grounding.mdetr.config import DEFAULT_WEIGHTS, MdetrConfig

log = structlog.get_logger(__name__)

ROLES = ("target", "base")
BORDER_PX = 2.0
"""px: a block whose depth-refined box comes this close to an image edge may be cut by it."""


class ImageRefused(GroundingError):
    """The image cannot be grounded as given (grayscale, or another aspect ratio)."""


class MdetrGrounder(Grounder[MdetrConfig]):
    """MDETR grounding (see the module docstring and docs/mdetr.md)."""

    config_cls = MdetrConfig
    conformance: ClassVar[dict[str, Any]] = {"min_iou": 0.5, "max_refusals": 0}
    """What the shipped weights promise to ``cell plugins check mdetr --conformance`` (run with
    the configuration the plugin ships)."""

    def _setup(self, context: StageContext) -> None:
        import torch

        from cell.core.text.encoder import TextEncoder, TextEncoderConfig
        from cell.plugins.grounding.mdetr.checkpoint import load_weights

        if self.config.num_threads > 0:
            torch.set_num_threads(self.config.num_threads)
        path = self.config.weights or str(DEFAULT_WEIGHTS)
        self.model, self.model_cfg, self.meta = load_weights(path)
        trained_with = self.meta.get("text_model", "minilm")
        text_model = self.config.text_model
        if text_model != trained_with:
            raise ConfigError(f"mdetr weights {path} were trained with text model {trained_with!r}, "
                              f"but text_model is {text_model!r}")
        self.encoder = TextEncoder(TextEncoderConfig(model=text_model, max_tokens=self.model_cfg.num_token_slots)).load()
        from cell.core.reader import InstructionReader
        self.reader = InstructionReader(self.config.reader_weights or None).load()
        self._torch = torch
        ms = self.config.min_score
        self.min_score = float(ms) if ms is not None else float(self.meta.get("min_score", 0.3))
        log.info("mdetr grounder ready", min_score=self.min_score, weights=str(path), image_size=self.model_cfg.image_size)

    # -- input -----------------------------------------------------------------------------------
    def prepare_image(self, rgb: np.ndarray) -> np.ndarray:
        """Check ``rgb`` (H×W×3 uint8) and resize it to the network input size."""
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ImageRefused(f"mdetr needs an H×W×3 RGB image, got shape {rgb.shape}: grayscale images are "
                               f"refused because colours are part of the instructions")
        if rgb.dtype != np.uint8:
            raise ImageRefused(f"mdetr needs a uint8 image, got {rgb.dtype}")
        sub = rgb[::4, ::4].astype(np.int16)
        if np.abs(sub[..., 0] - sub[..., 1]).max() <= 2 and np.abs(sub[..., 1] - sub[..., 2]).max() <= 2:
            raise ImageRefused("the image is grayscale (its three channels are equal): mdetr needs colour, "
                               "because colours are part of the instructions")
        W, H = self.model_cfg.image_size
        h, w = rgb.shape[:2]
        if (w, h) == (W, H):
            return np.ascontiguousarray(rgb)
        if abs((w / h) / (W / H) - 1.0) > self.config.aspect_tolerance or not self.config.resize:
            raise ImageRefused(f"image is {w}×{h}; mdetr takes {W}×{H} or any size with the aspect ratio "
                               f"{W}:{H} (resized); crop or pad the image to that ratio")
        return cv2.resize(rgb, (W, H), interpolation=cv2.INTER_AREA)

    # -- inference -------------------------------------------------------------------------------
    def infer(self, rgb: np.ndarray, instruction: str, depth: np.ndarray | None = None,
              K: np.ndarray | None = None, places: dict[str, str | None] | None = None) -> tuple[dict[str, Any], np.ndarray]:
        """Run the network on one image; returns (role decisions, token offsets). With ``depth``
        (H×W m, the size of ``rgb``) and ``K`` (3×3) the chosen boxes are refined from depth.
        ``places``: per role, the place in the picture its reference names (``"top left"`` …),
        which settles a choice between blocks that fit the phrase equally
        (:mod:`cell.plugins.grounding.mdetr.places`)."""
        from cell.plugins.grounding.mdetr.roles import predict_roles

        if not isinstance(instruction, str) or not instruction.strip():
            raise InstructionError("the instruction is empty")
        torch = self._torch
        img = self.prepare_image(rgb)
        tf = self.encoder.encode([instruction])
        with torch.no_grad():
            x = self.model.normalize_images(torch.from_numpy(img)[None])
            out = self.model(x, tf.features, tf.mask)
        decisions = predict_roles(out, 0, tf.offsets[0], text=instruction)
        meas = DepthMeasure(depth, K) if depth is not None and K is not None else None
        from cell.core.data.grounding import box_iou
        from cell.plugins.grounding.mdetr.attributes import verify_colors
        def iou(a: Any, b: Any) -> float:
            return box_iou(np.asarray(a), np.asarray(b))

        checked = verify_colors(decisions, rgb, instruction, iou, min_score=self.config.color_min_score, measure=meas)
        if meas is not None and any(unsatisfied(d) for d in checked.values()):
            checked = verify_colors(decisions, rgb, instruction, iou, min_score=self.config.color_min_score,
                                    measure=meas, extra=missed_blocks(decisions, meas))
        decisions = checked
        if meas is not None:
            from dataclasses import replace
            decisions = {r: replace(d, measured=meas.single_block(d.best),
                                    alternatives=tuple(a for a in d.alternatives if not meas.same_block(a, d.best)))
                         for r, d in decisions.items()}
            decisions = {r: replace(d, peers=decided_peers(d, instruction[d.span[0]:d.span[1]] if d.span else "",
                                                           meas, rgb))
                         for r, d in decisions.items()}
        if places:
            decisions = {r: self.settle_by_place(d, places.get(r)) for r, d in decisions.items()}
        if meas is not None:
            decisions = refine_decisions(decisions, meas)
        return decisions, tf.offsets[0]

    def settle_by_place(self, d: Any, place: str | None) -> Any:
        """``d`` with the block its ``place`` picks among the chosen one and its rivals as the
        choice, and no rivals left (:func:`~cell.plugins.grounding.mdetr.places.pick_by_place`);
        ``d`` unchanged without a place, without rivals, or when no block stands out."""
        from dataclasses import replace

        from cell.plugins.grounding.mdetr.places import pick_by_place

        if not place:
            return d
        rivals = self.rivals(d)
        if not rivals:
            return d
        cands = [d.best, *rivals]
        k = pick_by_place([c.box_xyxy for c in cands], place)
        if k is None:
            return d
        taken = {c.query for c in cands}
        return replace(d, best=cands[k], alternatives=tuple(a for a in d.alternatives if a.query not in taken),
                       peers=())

    def score_floor(self, d: Any) -> float:
        """The lowest role score grounded: ``min_score``; none for a candidate whose box shows
        the colour its phrase names (the colour check already demanded a mention score of
        ``color_min_score``, :func:`~cell.plugins.grounding.mdetr.attributes.verify_colors`), or
        whose depth-measured size fits the type its phrase names, or that lies where its
        phrase's relation says (the depth pixels show that block)."""
        return 0.0 if (d.color_fit or d.type_fit or d.relation_fit) else self.min_score

    def rivals(self, d: Any) -> list:
        """Alternatives that make the reference ambiguous (see the module docstring)."""
        floor = self.score_floor(d)
        close = [a for a in d.alternatives if a.score >= floor and a.score >= self.config.ambiguity_ratio * d.best.score]
        return close + [p for p in d.peers if all(p.query != a.query for a in close)]

    def refuses(self, d: Any) -> bool:
        """Whether :meth:`ground` refuses this role decision (not in view, or ambiguous)."""
        return (d.color_fit is False or d.type_in_view is False or d.best.score < self.score_floor(d)
                or bool(self.rivals(d)))

    def read(self, instruction: str) -> tuple[Any, str]:
        """(the reader's :class:`~cell.core.reader.ReadInstruction`, the text the network
        grounds). Raises :class:`~cell.core.errors.InstructionError` for an empty or overlong
        instruction and :class:`~cell.core.reader.NotAnInstruction` for one that asks for no
        assembly."""
        from cell.core.reader.canonical import canonical_instruction

        if not isinstance(instruction, str) or not instruction.strip():
            raise InstructionError("the instruction is empty")
        reading = self.reader.read(instruction).require()
        return reading, canonical_instruction(reading)[0]

    def ground_network(self, observation: Observation, instruction: str) -> GroundingResult:
        """The network alone, as MDETR is evaluated (see :meth:`Grounder.ground_network`): the
        instruction as given (no reader), the RGB image (depth is not read), each role's box the
        one its tokens score highest under the role tagger's own probabilities; no colour, type
        or relation check and no refusal. The action is None."""
        if not isinstance(instruction, str) or not instruction.strip():
            raise InstructionError("the instruction is empty")
        from cell.plugins.grounding.mdetr.roles import predict_roles

        torch = self._torch
        W, H = observation.width, observation.height
        img = self.prepare_image(observation.rgb)
        tf = self.encoder.encode([instruction])
        with torch.no_grad():
            out = self.model(self.model.normalize_images(torch.from_numpy(img)[None]), tf.features, tf.mask)
        decisions = predict_roles(out, 0, tf.offsets[0])
        scale = np.array([W, H, W, H], float)
        phrases = {}
        for role in ROLES:
            d = decisions[role]
            span = d.span
            phrase = instruction[span[0]:span[1]] if span else ""
            phrases[role] = GroundedPhrase(box_xyxy=_pixel_box(d.best.box_xyxy * scale, W, H),
                                           score=float(np.clip(d.best.score, 0.0, 1.0)), phrase=phrase,
                                           span=(span[0], span[1]) if span else None)
        return GroundingResult(target=phrases["target"], base=phrases["base"], image_size=(W, H),
                               instruction=instruction, action=None)

    def ground(self, observation: Observation, instruction: str) -> GroundingResult:
        t0 = time.perf_counter()
        reading, text = self.read(instruction)
        try:
            result = self._ground_reading(observation, instruction, reading, text)
        except NothingGrounded as exc:
            role = exc.role if exc.role in ROLES else None
            ref = getattr(reading, role) if role is not None else None
            if role is None or ref is None or ref.type is None or not loose_noun(ref, instruction):
                raise
            if ref.color is None and ref.place is None and ref.relation is None:
                raise  # "the plate" and nothing else: without its type it would be any block
            # "the green box": a noun people use for blocks of several types; the reader's type
            # was one guess, so the block is looked for again by everything else the phrase says
            retry = dataclasses.replace(reading, **{role: dataclasses.replace(ref, type=None)})
            log.debug("type dropped for a loose noun", role=role, type=ref.type, why=str(exc))
            try:
                result = self._ground_reading(observation, instruction, retry, canonical_instruction(retry)[0])
            except AmbiguousReference:
                raise
            except GroundingError:
                raise exc from None
        log.debug("grounded", ms=round(1000 * (time.perf_counter() - t0), 1))
        return result

    def _ground_reading(self, observation: Observation, instruction: str, reading: Any, text: str) -> GroundingResult:
        """:meth:`ground` for one reading of the instruction and its canonical ``text``."""
        W, H = observation.width, observation.height
        decisions, _ = self.infer(observation.rgb, text, observation.depth, observation.camera.intrinsics.K,
                                  places={r: _place(reading, r, instruction) for r in ROLES})
        scale = np.array([W, H, W, H], float)
        phrases: dict[str, GroundedPhrase] = {}
        for role in ROLES:
            d = decisions[role]
            ref = getattr(reading, role)
            read_as = text[d.span[0]:d.span[1]] if d.span else ""
            phrase = ref.phrase(instruction)
            note = f" (read as {read_as!r})" if read_as.lower() != phrase.lower() else ""
            if d.color_fit is False:
                raise NothingGrounded(f"no block in view matches the {role} phrase {phrase!r}{note} "
                                      f"(no candidate box shows {d.color})", role=role)
            if d.type_in_view is False:
                raise NothingGrounded(f"no block in view matches the {role} phrase {phrase!r}{note} "
                                      f"(depth measures no candidate as a {d.type_name})", role=role)
            floor = self.score_floor(d)
            if d.best.score < floor:
                raise NothingGrounded(f"no block in view matches the {role} phrase {phrase!r}{note} "
                                      f"(best score {d.best.score:.2f} < {floor:.2f})", role=role)
            rivals = self.rivals(d)
            if rivals:
                cands = [(_float_box(c.box_xyxy * scale), float(c.score)) for c in [d.best] + rivals]
                raise AmbiguousReference(f"the {role} phrase {phrase!r}{note} fits {len(cands)} blocks "
                                         f"(scores {', '.join(f'{c[1]:.2f}' for c in cands)})",
                                         role=role, candidates=cands)
            box = _pixel_box(d.best.box_xyxy * scale, W, H)
            phrases[role] = GroundedPhrase(box_xyxy=box, score=d.confidence(), phrase=phrase, span=ref.span,
                                           block_type=ref.type)
        return GroundingResult(target=phrases["target"], base=phrases["base"], image_size=(W, H),
                               instruction=instruction,
                               action=reading.action)


def _place(reading: Any, role: str, instruction: str) -> str | None:
    """Where ``role``'s reference says its block is: the reader's place, else a place said right
    after the reference that the reader left out (:func:`~cell.core.reader.place_after.place_after`).
    It only breaks a tie between blocks that fit the phrase equally (:meth:`MdetrGrounder.settle_by_place`)."""
    ref = getattr(reading, role)
    if ref.place is not None:
        return str(ref.place)
    other = getattr(reading, "base" if role == "target" else "target")
    return place_after(ref, instruction, other)


class DepthMeasure:
    """Candidates' blocks measured from ``depth`` (H×W m; ``K`` 3×3), cached per query: the
    block's pixels (:func:`cell.core.depth.segment.segment_block`, a block part beyond an
    occluder joining the block), its size (:func:`cell.core.depth.measure.measure_region`) and
    centre. It is the :class:`~.attributes.BlockMeasure` that
    :func:`~.attributes.verify_colors` takes; a type fit also reads the opening in the block's
    top (:func:`cell.core.blocks.identify.size_fits_type`)."""

    def __init__(self, depth: np.ndarray, K: np.ndarray) -> None:
        from cell.core.depth.segment import BoxRefineConfig

        self.depth, self.K = depth, K
        self.refine = BoxRefineConfig()
        H, W = np.asarray(depth).shape[:2]
        self.scale = np.array([W, H, W, H], float)
        self._found: dict[int, Any] = {}
        self._size: dict[int, Any] = {}

    def find(self, c: Any) -> Any:
        """What depth shows in the candidate's box (:class:`~cell.core.depth.segment.BlockFind`)."""
        from cell.core.depth.segment import find_block

        if c.query not in self._found:
            self._found[c.query] = find_block(self.depth, self.K, c.box_xyxy * self.scale, self.refine)
        return self._found[c.query]

    def segment(self, c: Any) -> Any:
        """(refined box xyxy px, :class:`~cell.core.depth.segment.BlockRegion`) of the
        candidate's block, or None (:func:`cell.core.depth.segment.segment_block`)."""
        f = self.find(c)
        return (f.box, f.region) if f.status == "found" else None

    def _region(self, c: Any) -> Any:
        found = self.segment(c)
        return None if found is None else found[1]

    def pixels(self, c: Any) -> tuple[np.ndarray, np.ndarray] | None:
        """(rows, cols) px of the candidate's block pixels, or None."""
        region = self._region(c)
        return None if region is None or region.rows is None else (region.rows, region.cols)

    def _measured(self, c: Any) -> Any:
        """The candidate's :class:`~cell.core.depth.measure.BlockSize` (cached), or None when
        depth shows no block in its box."""
        from cell.core.depth.measure import measure_region

        region = self._region(c)
        if region is None:
            return None
        if c.query not in self._size:
            self._size[c.query] = measure_region(region)
        return self._size[c.query]

    def unmeasured(self, c: Any) -> bool:
        """Whether depth cannot say what the candidate's box holds: most of its pixels have no
        depth (:class:`~cell.core.depth.segment.BlockFind` ``no_depth``: nearer than the camera's
        minimum range, dark surfaces). Such a box counts as holding a block of undecidable
        type, its colour read on the box."""
        return self.find(c).status == "no_depth"

    def fits(self, c: Any, type_name: str) -> bool | None:
        """Whether the candidate's block can be a ``type_name`` (None: undecidable); False for a
        box in which depth shows no block."""
        from cell.core.blocks.identify import size_fits_type

        if self.unmeasured(c):
            return None
        if self._region(c) is None:
            return False  # no block stands out of the table in this box: it is no block of any type
        fit = size_fits_type(self._measured(c), type_name)
        if fit is False and self.cut_by_border(c):
            return None  # the image shows only part of the block: its measured size says too little
        return fit

    def cut_by_border(self, c: Any) -> bool:
        """Whether the candidate's block reaches the image border (its refined box lies within
        :data:`BORDER_PX` of an edge): part of it may be outside the image."""
        found = self.segment(c)
        if found is None:
            return False
        x1, y1, x2, y2 = (float(v) for v in found[0])
        W, H = self.scale[0], self.scale[1]
        return x1 <= BORDER_PX or y1 <= BORDER_PX or x2 >= W - BORDER_PX or y2 >= H - BORDER_PX

    def single_block(self, c: Any) -> bool:
        """Whether the candidate's block pixels measure as one block of some type (a type fits
        its size for sure); False for no clean region, or one that is too tall or fits no type
        (several blocks piled or touching)."""
        from cell.core.blocks.identify import size_fits_type
        from cell.core.blocks.vocabulary import BLOCK_TYPES

        if self._region(c) is None:
            return False
        size = self._measured(c)
        return any(size_fits_type(size, t) is True for t in BLOCK_TYPES)

    def same_block(self, a: Any, b: Any) -> bool:
        """Whether depth shows the same block in both candidates' boxes: the smaller of their
        refined boxes lies more than half inside the other (two boxes of one block, or of a part
        of it, are one referent, not an ambiguity); False where either box shows no block."""
        fa, fb = self.segment(a), self.segment(b)
        if fa is None or fb is None:
            return False
        (ax1, ay1, ax2, ay2), (bx1, by1, bx2, by2) = (tuple(float(v) for v in f[0]) for f in (fa, fb))
        iw, ih = max(0.0, min(ax2, bx2) - max(ax1, bx1)), max(0.0, min(ay2, by2) - max(ay1, by1))
        smaller = min((ax2 - ax1) * (ay2 - ay1), (bx2 - bx1) * (by2 - by1))
        return smaller > 0 and iw * ih / smaller > 0.5

    def only_type(self, c: Any, type_name: str) -> bool:
        """Whether depth measures the candidate's block as ``type_name`` and as no other type."""
        from cell.core.blocks.identify import size_fits_type
        from cell.core.blocks.vocabulary import BLOCK_TYPES

        if self._region(c) is None or self.cut_by_border(c):
            return False
        size = self._measured(c)
        return (size_fits_type(size, type_name) is True
                and not any(size_fits_type(size, t) is True for t in BLOCK_TYPES if t != type_name))

    def is_block(self, c: Any) -> bool:
        """Whether the candidate's box holds a block standing out of the table (True where
        depth cannot tell, :meth:`unmeasured`): pixels stand out, and they are no sheet
        (:meth:`is_sheet`)."""
        if self.unmeasured(c):
            return True
        return self._region(c) is not None and not self.is_sheet(c)

    def is_sheet(self, c: Any) -> bool:
        """Whether the candidate's pixels are a long thin sheet no block of the catalogue makes:
        a footprint thinner than half the thinnest block side and longer than the longest one
        (the side face of a raised table seen edge-on against the floor)."""
        from cell.core.blocks.catalog import get_block
        from cell.core.blocks.vocabulary import BLOCK_TYPES

        if self._region(c) is None:
            return False
        size = self._measured(c)
        sides = [float(v) for t in BLOCK_TYPES for v in get_block(t).extents]
        return size.short < 0.5 * min(sides) and size.long > max(sides)

    def locate(self, c: Any) -> np.ndarray | None:
        """The centre (camera frame, m) of the candidate's block pixels, or None."""
        region = self._region(c)
        return None if region is None else region.points.mean(axis=0)


PROPOSAL_QUERY = 1_000_000
"""Query index of the first depth proposal among a role's candidates (:func:`missed_blocks`):
far beyond any network query."""
PROPOSAL_IOU = 0.3
"""A depth proposal overlapping a network candidate by this IoU or more is that candidate's
block, not a missed one."""


def unsatisfied(d: Any) -> bool:
    """Whether a checked role decision's chosen box fails what its phrase names: a colour it
    does not show, a type depth measures it is not, or a type no candidate is. Only then are
    the blocks the network missed looked for (:func:`missed_blocks`; finding them costs about
    60 ms of a 640×480 image)."""
    return ((d.color is not None and d.color_fit is not True) or d.type_fit is False
            or d.type_in_view is False)


def missed_blocks(decisions: dict[str, Any], meas: "DepthMeasure") -> tuple:
    """Candidates (score 0, normalised xyxy) for the blocks depth shows and the network proposed
    no box for: the boxes of :func:`cell.core.depth.proposals.block_proposals` that overlap no
    candidate of either role by :data:`PROPOSAL_IOU` and whose pixels measure as one block of
    some type (:meth:`DepthMeasure.single_block`: not the edge of a second surface, not blocks
    piled or touching). They let the colour and type checks find a block the detector missed
    (:func:`~cell.plugins.grounding.mdetr.attributes.verify_colors`)."""
    from cell.core.data.grounding import box_iou
    from cell.core.depth.proposals import block_proposals
    from cell.plugins.grounding.mdetr.roles import RoleCandidate

    known = [c.box_xyxy * meas.scale for d in decisions.values() for c in d.candidates()]
    out: list[Any] = []
    for box in block_proposals(meas.depth, meas.K):
        if any(box_iou(box, k) >= PROPOSAL_IOU for k in known):
            continue
        c = RoleCandidate(PROPOSAL_QUERY + len(out), box / meas.scale, 0.0)
        if meas.single_block(c):
            out.append(c)
    return tuple(out)


PEER_COLOR_FRACTION = 0.4
"""Fraction of a block's depth pixels that must show a colour for the block to be *decidedly*
of that colour (:func:`decided_peers`)."""


def decided_peers(d: Any, phrase: str, meas: DepthMeasure, rgb: np.ndarray) -> tuple:
    """The role's alternatives that depth and colour show to be what ``phrase`` says as surely
    as its chosen block: for a phrase the rule reader reads whole, naming a colour and/or a type
    and no relation, the other blocks (:meth:`DepthMeasure.same_block` excluded) whose depth
    pixels measure as one block of some type (:meth:`DepthMeasure.single_block`: not the edge of
    a raised table seen against the floor, not blocks piled or touching), show that colour
    (:data:`PEER_COLOR_FRACTION`) and measure as that type and no other.
    Such a phrase fits them all, whatever the network's scores: the reference is ambiguous.
    Empty when the chosen block itself is not decidedly so."""
    from cell.plugins.grounding.mdetr.attributes import (phrase_color, phrase_is_read, phrase_relation,
                                                         phrase_type, pixel_color_fraction)

    if not phrase_is_read(phrase) or phrase_relation(phrase) is not None:
        return ()
    color, type_name = phrase_color(phrase), phrase_type(phrase)
    if color is None and type_name is None:
        return ()

    def decided(x: Any) -> bool:
        px = meas.pixels(x)
        if px is None or not meas.single_block(x):
            return False
        if color is not None and pixel_color_fraction(rgb, px[0], px[1], color) < PEER_COLOR_FRACTION:
            return False
        return type_name is None or meas.only_type(x, type_name)

    if not decided(d.best):
        return ()
    return tuple(a for a in d.alternatives if not meas.same_block(a, d.best) and decided(a))


def refine_decisions(decisions: dict[str, Any], meas: DepthMeasure) -> dict[str, Any]:
    """``decisions`` with each role's best box (normalised xyxy) tightened around its block's
    depth pixels (:meth:`DepthMeasure.segment`, shared with the type and relation checks); a
    box that cannot be refined is kept."""
    from dataclasses import replace

    out = dict(decisions)
    for role, d in decisions.items():
        found = meas.segment(d.best)
        if found is not None:
            out[role] = replace(d, best=replace(d.best, box_xyxy=found[0] / meas.scale))
    return out


def _float_box(b: np.ndarray) -> tuple[float, float, float, float]:
    """A box (x1, y1, x2, y2) as four Python floats."""
    x1, y1, x2, y2 = (float(v) for v in b)
    return x1, y1, x2, y2


def _pixel_box(b: np.ndarray, W: int, H: int) -> np.ndarray:
    """Clip to the image and keep at least one pixel of width and height."""
    x1, y1, x2, y2 = (float(v) for v in b)
    x1, x2 = min(max(x1, 0.0), W - 1.0), min(max(x2, 0.0), float(W))
    y1, y2 = min(max(y1, 0.0), H - 1.0), min(max(y2, 0.0), float(H))
    x2, y2 = max(x2, x1 + 1.0), max(y2, y1 + 1.0)
    return np.array([x1, y1, min(x2, float(W)), min(y2, float(H))])

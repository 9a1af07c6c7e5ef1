"""Physically based materials (Cycles' principled BSDF) for the blocks, the support plane and
the floor, all procedural (no image files). Colours are given in sRGB 0–1 and converted to
Blender's linear scene colours; every random choice comes from the image's generator."""

from __future__ import annotations

import colorsys
from typing import Any

import numpy as np

from cell.plugins.hardware.pybullet.datagen.config import BlenderConfig


def srgb_to_linear(c: np.ndarray | tuple[float, ...]) -> np.ndarray:
    """Linear values of sRGB components in [0, 1] (the IEC 61966-2-1 curve)."""
    a = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(a <= 0.04045, a / 12.92, ((a + 0.055) / 1.055) ** 2.4)


def jitter_color(srgb: tuple[float, float, float], rng: np.random.Generator, hue_deg: float, saturation: float,
                 value: float) -> tuple[float, float, float]:
    """An sRGB colour near ``srgb``: hue ± ``hue_deg``, saturation and value × [1 − x, 1 + x]."""
    h, s, v = colorsys.rgb_to_hsv(*(float(x) for x in srgb))
    h = (h + rng.uniform(-hue_deg, hue_deg) / 360.0) % 1.0
    s = float(np.clip(s * rng.uniform(1.0 - saturation, 1.0 + saturation), 0.0, 1.0))
    v = float(np.clip(v * rng.uniform(1.0 - value, 1.0 + value), 0.0, 1.0))
    r, g, b = colorsys.hsv_to_rgb(h, s, v)
    return float(r), float(g), float(b)


class _Nodes:
    """A material's node tree with small helpers (create a node with inputs set, link sockets)."""

    def __init__(self, bpy: Any, name: str) -> None:
        self.material = bpy.data.materials.new(name)
        if self.material.node_tree is None:  # Blender < 5 creates the tree on demand
            self.material.use_nodes = True
        self.tree = self.material.node_tree
        self.tree.nodes.clear()
        self.out = self.tree.nodes.new("ShaderNodeOutputMaterial")
        self.bsdf = self.node("ShaderNodeBsdfPrincipled")
        self.link(self.bsdf.outputs["BSDF"], self.out.inputs["Surface"])

    def node(self, kind: str, **inputs: Any) -> Any:
        n = self.tree.nodes.new(kind)
        for k, v in inputs.items():
            n.inputs[k.replace("_", " ")].default_value = v
        return n

    def link(self, a: Any, b: Any) -> None:
        self.tree.links.new(a, b)

    def ramp(self, factor: Any, c0: np.ndarray, c1: np.ndarray) -> Any:
        """A colour ramp from linear colour ``c0`` to ``c1`` driven by the socket ``factor``."""
        r = self.tree.nodes.new("ShaderNodeValToRGB")
        r.color_ramp.elements[0].color = (*(float(v) for v in c0), 1.0)
        r.color_ramp.elements[1].color = (*(float(v) for v in c1), 1.0)
        self.link(factor, r.inputs["Fac"] if "Fac" in r.inputs else r.inputs[0])
        return r

    def object_coords(self, rng: np.random.Generator, scale: float) -> Any:
        """Object-space coordinates (m) scaled by ``scale`` and offset at random (so textures of
        two objects never line up)."""
        tc = self.tree.nodes.new("ShaderNodeTexCoord")
        mp = self.tree.nodes.new("ShaderNodeMapping")
        mp.inputs["Location"].default_value = tuple(float(v) for v in rng.uniform(-50.0, 50.0, 3))
        mp.inputs["Rotation"].default_value = tuple(float(v) for v in rng.uniform(-np.pi, np.pi, 3))
        mp.inputs["Scale"].default_value = (scale, scale, scale)
        self.link(tc.outputs["Object"], mp.inputs["Vector"])
        return mp.outputs["Vector"]

    def bump(self, height: Any, strength: float, distance: float) -> None:
        b = self.node("ShaderNodeBump", Strength=float(strength), Distance=float(distance))
        self.link(height, b.inputs["Height"])
        self.link(b.outputs["Normal"], self.bsdf.inputs["Normal"])


def _set(bsdf: Any, **values: Any) -> None:
    for k, v in values.items():
        bsdf.inputs[k.replace("_", " ")].default_value = v


def block_material(bpy: Any, name: str, srgb: tuple[float, float, float], rng: np.random.Generator,
                   cfg: BlenderConfig) -> Any:
    """Painted wood (a faint grain under the paint, a light clear coat) or, with probability
    ``cfg.p_plastic``, smoother plastic, in a colour near the catalogue colour ``srgb`` (0–1)."""
    m = _Nodes(bpy, name)
    plastic = bool(rng.uniform() < cfg.p_plastic)
    base = srgb_to_linear(jitter_color(srgb, rng, cfg.block_hue_deg, cfg.block_saturation, cfg.block_value))
    rough = float(rng.uniform(*cfg.block_roughness)) * (0.6 if plastic else 1.0)
    coat = float(rng.uniform(*cfg.block_coat))
    _set(m.bsdf, Roughness=rough, Coat_Weight=coat, Coat_Roughness=float(rng.uniform(*cfg.block_coat_roughness)),
         Specular_IOR_Level=float(rng.uniform(0.4, 0.6)))
    if plastic:
        _set(m.bsdf, Base_Color=(*(float(v) for v in base), 1.0))
        return m.material
    # painted wood: growth rings seen through the paint (± a few % of value) and a faint relief
    vec = m.object_coords(rng, 1.0)
    wave = m.node("ShaderNodeTexWave", Scale=float(rng.uniform(20.0, 60.0)), Distortion=float(rng.uniform(2.0, 8.0)),
                  Detail=2.0)
    wave.wave_type = "RINGS"
    m.link(vec, wave.inputs["Vector"])
    depth = float(rng.uniform(0.02, 0.06))
    ramp = m.ramp(wave.outputs["Factor" if "Factor" in wave.outputs else "Fac"], base * (1.0 - depth), base * (1.0 + depth))
    m.link(ramp.outputs["Color"], m.bsdf.inputs["Base Color"])
    noise = m.node("ShaderNodeTexNoise", Scale=float(rng.uniform(200.0, 600.0)), Detail=3.0)
    m.link(vec, noise.inputs["Vector"])
    m.bump(noise.outputs["Factor" if "Factor" in noise.outputs else "Fac"], float(rng.uniform(0.02, 0.08)), 0.0005)
    return m.material


TABLE_STYLES: tuple[str, ...] = ("wood", "tiles", "speckle", "plain")


def table_material(bpy: Any, rgb: tuple[float, float, float], rng: np.random.Generator) -> Any:
    """The support plane: procedural wood, tiles, speckled laminate or a plain matt board, its
    colours around the simulator's plane colour ``rgb`` (sRGB 0–1)."""
    m = _Nodes(bpy, "table")
    style = TABLE_STYLES[int(rng.integers(len(TABLE_STYLES)))]
    c = srgb_to_linear(jitter_color(rgb, rng, 10.0, 0.2, 0.15))
    c2 = c * rng.uniform(0.55, 0.85, 3)
    _set(m.bsdf, Roughness=float(rng.uniform(0.35, 0.9)), Specular_IOR_Level=float(rng.uniform(0.3, 0.6)))
    vec = m.object_coords(rng, 1.0)
    fac_name = "Factor"
    if style == "wood":
        tex = m.node("ShaderNodeTexWave", Scale=float(rng.uniform(3.0, 12.0)), Distortion=float(rng.uniform(3.0, 10.0)),
                     Detail=float(rng.uniform(2.0, 6.0)))
        tex.wave_type = "BANDS"
    elif style == "tiles":
        tex = m.node("ShaderNodeTexBrick", Scale=float(rng.uniform(4.0, 12.0)), Mortar_Size=float(rng.uniform(0.005, 0.03)))
        tex.inputs["Color1"].default_value = (1.0, 1.0, 1.0, 1.0)
        tex.inputs["Color2"].default_value = (0.7, 0.7, 0.7, 1.0)
        tex.inputs["Mortar"].default_value = (0.0, 0.0, 0.0, 1.0)
        fac_name = "Color"
    elif style == "speckle":
        tex = m.node("ShaderNodeTexVoronoi", Scale=float(rng.uniform(80.0, 300.0)))
        fac_name = "Distance"
    else:
        tex = m.node("ShaderNodeTexNoise", Scale=float(rng.uniform(2.0, 10.0)), Detail=2.0)
    m.link(vec, tex.inputs["Vector"])
    out = tex.outputs[fac_name] if fac_name in tex.outputs else tex.outputs[0]
    ramp = m.ramp(out, c2, c)
    m.link(ramp.outputs["Color"], m.bsdf.inputs["Base Color"])
    grain = m.node("ShaderNodeTexNoise", Scale=float(rng.uniform(100.0, 400.0)), Detail=4.0)
    m.link(vec, grain.inputs["Vector"])
    m.bump(grain.outputs[0], float(rng.uniform(0.02, 0.15)), 0.001)
    return m.material


def floor_material(bpy: Any, rng: np.random.Generator) -> Any:
    """The floor beyond the table: a grey (tinted up to 25 %) concrete- or carpet-like noise, or
    large tiles, matt."""
    m = _Nodes(bpy, "floor")
    grey = rng.uniform(0.12, 0.86)
    c = srgb_to_linear(np.clip(grey * rng.uniform(0.75, 1.25, 3), 0.0, 1.0))
    c2 = c * rng.uniform(0.5, 0.9)
    _set(m.bsdf, Roughness=float(rng.uniform(0.6, 1.0)), Specular_IOR_Level=float(rng.uniform(0.2, 0.5)))
    vec = m.object_coords(rng, 1.0)
    if rng.uniform() < 0.3:
        tex = m.node("ShaderNodeTexChecker", Scale=float(rng.uniform(1.0, 4.0)))
        tex.inputs["Color1"].default_value = (1.0, 1.0, 1.0, 1.0)
        tex.inputs["Color2"].default_value = (0.6, 0.6, 0.6, 1.0)
        out = tex.outputs["Color"]
    else:
        tex = m.node("ShaderNodeTexNoise", Scale=float(rng.uniform(5.0, 60.0)), Detail=float(rng.uniform(2.0, 8.0)))
        out = tex.outputs[0]
    m.link(vec, tex.inputs["Vector"])
    ramp = m.ramp(out, c2, c)
    m.link(ramp.outputs["Color"], m.bsdf.inputs["Base Color"])
    return m.material

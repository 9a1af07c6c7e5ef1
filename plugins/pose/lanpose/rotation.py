"""Rotation parametrisations: the continuous 6-D representation (first two columns of R,
Gram–Schmidt) and the allocentric ↔ egocentric conversion of GDR-Net.

Allocentric: the rotation as seen by a camera that looks straight at the object centre. With
r = t/|t| the ray to the object centre (camera frame, OpenCV) and c = (0, 0, 1) the optical
axis, Rc = Rot(c × r, angle(c, r)) turns c onto r; then R_ego = Rc · R_allo and
R_allo = Rcᵀ · R_ego. Rotations are 3×3 (batched as …×3×3), translations in metres.
"""

from __future__ import annotations

import numpy as np
import torch


def rot6d_to_matrix(x: torch.Tensor) -> torch.Tensor:
    """B×6 (columns a1 = x[:, 0:3], a2 = x[:, 3:6]) → B×3×3 rotation with columns
    (a1/|a1|, z × x, normalise(a1 × a2))."""
    a1, a2 = x[..., 0:3], x[..., 3:6]
    b1 = torch.nn.functional.normalize(a1, dim=-1, eps=1e-8)
    b3 = torch.nn.functional.normalize(torch.cross(b1, a2, dim=-1), dim=-1, eps=1e-8)
    b2 = torch.cross(b3, b1, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


def matrix_to_rot6d(R: torch.Tensor) -> torch.Tensor:
    """B×3×3 → B×6: the first two columns, column-major (inverse of :func:`rot6d_to_matrix`)."""
    return torch.cat([R[..., :, 0], R[..., :, 1]], dim=-1)


def _ray_rotation(t: torch.Tensor) -> torch.Tensor:
    """B×3 translations → B×3×3 Rc that turns the optical axis (0, 0, 1) onto t/|t|
    (Rodrigues; identity when t is on the axis)."""
    r = torch.nn.functional.normalize(t, dim=-1, eps=1e-9)
    c = torch.zeros_like(r)
    c[..., 2] = 1.0
    axis = torch.cross(c, r, dim=-1)
    s = axis.norm(dim=-1, keepdim=True)  # sin θ
    cos = r[..., 2:3]
    k = axis / s.clamp_min(1e-9)
    kx, ky, kz = k[..., 0], k[..., 1], k[..., 2]
    zero = torch.zeros_like(kx)
    Kx = torch.stack([torch.stack([zero, -kz, ky], -1), torch.stack([kz, zero, -kx], -1),
                      torch.stack([-ky, kx, zero], -1)], -2)
    eye = torch.eye(3, dtype=t.dtype, device=t.device).expand_as(Kx)
    s3, c3 = s[..., None], cos[..., None]
    R = eye + s3 * Kx + (1 - c3) * (Kx @ Kx)
    on_axis = (s[..., 0] < 1e-9)[..., None, None]
    return torch.where(on_axis, eye, R)


def allo_to_ego(R_allo: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Allocentric B×3×3 rotations + B×3 translations (m, camera frame) → egocentric B×3×3."""
    return _ray_rotation(t) @ R_allo


def ego_to_allo(R_ego: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Egocentric B×3×3 rotations + B×3 translations (m, camera frame) → allocentric B×3×3."""
    return _ray_rotation(t).transpose(-1, -2) @ R_ego


def closest_symmetric(R_est: torch.Tensor, R_gt: torch.Tensor, syms: torch.Tensor) -> torch.Tensor:
    """For each sample the symmetric equivalent R_gt·S_k closest to R_est (max trace of
    R_estᵀ R_gt S_k, i.e. least rotation angle). ``syms``: B×K×3×3 (padded with repeats of the
    identity); returns B×3×3 (no gradient flows through the choice)."""
    with torch.no_grad():
        cand = R_gt[:, None] @ syms  # B×K×3×3
        tr = (R_est.detach()[:, None] * cand).sum(dim=(-1, -2))
        k = tr.argmax(dim=1)
    return R_gt @ syms[torch.arange(len(k), device=syms.device), k]


def canonical_rotation(R_ego: torch.Tensor, t: torch.Tensor, syms: torch.Tensor) -> torch.Tensor:
    """The view-canonical symmetric equivalent R·S_k of egocentric rotations (B×3×3, at
    translations B×3 m): the S_k (``syms`` B×K×3×3) whose allocentric R_allo·S_k is closest to
    the identity — the frame the XYZ targets of symmetric blocks are expressed in, which the
    ROI's appearance determines. No gradient flows through the choice of k."""
    with torch.no_grad():
        R_allo = ego_to_allo(R_ego.detach(), t.detach())
        tr = (R_allo.transpose(-1, -2)[:, None] * syms).sum(dim=(-1, -2))  # trace(R_allo S_k)
        k = tr.argmax(dim=1)
    return R_ego @ syms[torch.arange(len(k), device=syms.device), k]


def canonical_symmetry(R_allo: np.ndarray, syms: np.ndarray) -> int:
    """Index k of the symmetry S_k (K×3×3) making R_allo·S_k closest to the identity: the
    view-consistent representative used for the XYZ / region targets of symmetric blocks."""
    tr = np.einsum("ij,kji->k", R_allo, syms)  # trace(R S_k)
    return int(np.argmax(tr))

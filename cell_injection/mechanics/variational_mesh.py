"""
Moving meshes of the meridian and assembly of the discrete energy, volume and their derivatives.

The nodes' material angles are affine in a few dense unknowns ``s`` (the contact edges psi_B and
psi_E), ``psi = psi0 + psi_coef @ s``: every region keeps its nodes at fixed fractions of its
angular range, so a contact edge moves smoothly instead of jumping from node to node.  The node
coordinates that are unknown (``y``) are numbered along the meridian, so the Hessian in ``y`` is
banded (an element couples two neighbouring nodes); ``s`` and the pressure border it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .variational_elements import element_energy, element_volume, reference_volume

REGION_SUBSTRATE, REGION_FREE, REGION_NEEDLE = "AB", "BE", "EF"


def graded_fractions(n, cluster, strength):
    """
    n + 1 increasing fractions from 0 to 1, spacing reduced near the ``cluster`` end(s).

    ``cluster`` is "left", "right" or "both"; ``strength`` in [0, 1) is the relative spacing
    reduction there (0 = uniform).  Smooth maps, so the mesh ratio stays bounded.
    """
    x = np.linspace(0.0, 1.0, n + 1)
    b = float(strength)
    if cluster == "left":
        f = x - b * np.sin(np.pi * x) / np.pi
    elif cluster == "right":
        f = x + b * np.sin(np.pi * x) / np.pi
    elif cluster == "both":
        f = x - b * np.sin(2.0 * np.pi * x) / (2.0 * np.pi)
    else:
        raise ValueError(cluster)
    f[0], f[-1] = 0.0, 1.0
    return f


@dataclass
class Mesh:
    """Topology of a discretised meridian: which coordinates are unknown, how psi moves."""

    psi0: np.ndarray          # (nn,)
    psi_coef: np.ndarray      # (nn, ns)
    rho_fixed: np.ndarray     # (nn,) value where rho is prescribed, NaN where unknown
    eta_fixed: np.ndarray     # (nn,) value where eta is prescribed, NaN where unknown
    needle: np.ndarray        # (nn,) bool: eta is the needle height (set per solve)
    region: np.ndarray        # (ne,) region label of each element
    node_region: np.ndarray   # (nn,) region label of each node (B in AB, E in EF)

    def __post_init__(self):
        nn = self.psi0.shape[0]
        self.n_nodes = nn
        self.n_elements = nn - 1
        self.ns = self.psi_coef.shape[1]
        idx = -np.ones((nn, 2), dtype=int)
        k = 0
        for i in range(nn):            # numbered along the meridian: banded Hessian
            if np.isnan(self.rho_fixed[i]):
                idx[i, 0] = k
                k += 1
            if np.isnan(self.eta_fixed[i]) and not self.needle[i]:
                idx[i, 1] = k
                k += 1
        self.idx = idx
        self.ny = k
        a = np.arange(nn - 1)
        self.loc = np.stack([idx[a, 0], idx[a, 1], idx[a + 1, 0], idx[a + 1, 1]], axis=1)
        valid = self.loc >= 0
        spread = [self.loc[e][valid[e]] for e in range(nn - 1)]
        self.bw = max([int(v.max() - v.min()) for v in spread if v.size] + [0])
        # flat positions of each (i, j) local pair in LAPACK band storage (2 bw + 1, ny)
        gi = self.loc[:, :, None] * np.ones((1, 1, 4), dtype=int)
        gj = self.loc[:, None, :] * np.ones((1, 4, 1), dtype=int)
        pair = (gi >= 0) & (gj >= 0)
        self.band_mask = pair
        self.band_flat = ((self.bw + gi - gj) * self.ny + gj)[pair]
        self.band_shape = (2 * self.bw + 1, self.ny)
        self.y_mask = valid

    # --- coordinates --------------------------------------------------------------------
    def psi(self, s):
        return self.psi0 + self.psi_coef @ np.asarray(s, dtype=float)

    def positions(self, y, eta_needle):
        rho = self.rho_fixed.copy()
        eta = self.eta_fixed.copy()
        eta[self.needle] = eta_needle
        m = self.idx[:, 0] >= 0
        rho[m] = y[self.idx[m, 0]]
        m = self.idx[:, 1] >= 0
        eta[m] = y[self.idx[m, 1]]
        return rho, eta

    def pack(self, rho, eta):
        y = np.empty(self.ny)
        m = self.idx[:, 0] >= 0
        y[self.idx[m, 0]] = rho[m]
        m = self.idx[:, 1] >= 0
        y[self.idx[m, 1]] = eta[m]
        return y


@dataclass
class Assembly:
    energy: float
    volume: float
    grad_u_nodes: np.ndarray   # (nn, 2): dU/d(rho, eta) at every node, fixed ones included
    grad_v_nodes: np.ndarray   # (nn, 2)
    grad_u_y: np.ndarray
    grad_v_y: np.ndarray
    grad_u_s: np.ndarray
    band: np.ndarray           # Hessian of U - P V in y, LAPACK band storage
    h_ys: np.ndarray           # (ny, ns)
    h_ss: np.ndarray           # (ns, ns)
    v_target: float            # the volume the deformed polygon must enclose
    grad_vt_s: np.ndarray      # (ns,) its dependence on the moving mesh
    hess_vt_s: np.ndarray      # (ns, ns)
    lm: np.ndarray
    lc: np.ndarray
    state: np.ndarray          # tension-field state per element


def _scatter_nodes(nn, local_grad):
    """Sum (ne, 4) element gradients into (nn, 2) node gradients."""
    out = np.zeros((nn, 2))
    out[:-1] += local_grad[:, 0:2]
    out[1:] += local_grad[:, 2:4]
    return out


def assemble(mesh, law, y, s, pressure, eta_needle, *, tension_field=False,
             slack_stiffness=1e-6, hessian=True, volume_ratio=1.0, reference_volume_target=True):
    """
    Energy, volume, the volume target and their derivatives at one discrete state.

    The target is ``volume_ratio`` times the volume of the undeformed polygon at the current
    mesh (``reference_volume_target``) or times 4 pi / 3.
    """
    rho, eta = mesh.positions(y, eta_needle)
    psi = mesh.psi(s)
    ra, rb, za, zb = rho[:-1], rho[1:], eta[:-1], eta[1:]
    el = element_energy(law, ra, za, rb, zb, psi[:-1], psi[1:], tension_field=tension_field,
                        slack_stiffness=slack_stiffness, hessian=hessian)
    vol, gv, hv = element_volume(ra, za, rb, zb, hessian=hessian)
    nn = mesh.n_nodes
    gu_nodes = _scatter_nodes(nn, el.grad[:, 0:4])
    gv_nodes = _scatter_nodes(nn, gv)
    m = mesh.idx >= 0
    grad_u_y = np.zeros(mesh.ny)
    grad_v_y = np.zeros(mesh.ny)
    grad_u_y[mesh.idx[m]] = gu_nodes[m]
    grad_v_y[mesh.idx[m]] = gv_nodes[m]
    ca, cb = mesh.psi_coef[:-1], mesh.psi_coef[1:]
    grad_u_s = el.grad[:, 4] @ ca + el.grad[:, 5] @ cb
    ns = mesh.ns
    if reference_volume_target:
        vr, gvr, hvr = reference_volume(psi[:-1], psi[1:])
        v_target = volume_ratio * float(vr.sum())
        grad_vt_s = volume_ratio * (gvr[:, 0] @ ca + gvr[:, 1] @ cb)
    else:
        v_target = volume_ratio * 4.0 * np.pi / 3.0
        grad_vt_s = np.zeros(ns)
    band = h_ys = h_ss = hess_vt_s = None
    if hessian:
        hl = el.hess[:, 0:4, 0:4] - pressure * hv
        band = np.bincount(mesh.band_flat, weights=hl[mesh.band_mask],
                           minlength=mesh.band_shape[0] * mesh.ny).reshape(mesh.band_shape)
        # position-angle coupling, chained through dpsi/ds
        hps = (el.hess[:, 0:4, 4, None] * ca[:, None, :]
               + el.hess[:, 0:4, 5, None] * cb[:, None, :])            # (ne, 4, ns)
        h_ys = np.zeros((mesh.ny, ns))
        if ns:
            vm = mesh.y_mask
            for k in range(ns):
                h_ys[:, k] = np.bincount(mesh.loc[vm], weights=hps[:, :, k][vm],
                                         minlength=mesh.ny)
        cc = np.stack([ca, cb], axis=1)                                 # (ne, 2, ns)
        cct = cc.transpose(0, 2, 1)
        h_ss = (cct @ el.hess[:, 4:6, 4:6] @ cc).sum(axis=0)
        hess_vt_s = (volume_ratio * (cct @ hvr @ cc).sum(axis=0)
                     if reference_volume_target else np.zeros((ns, ns)))
    return Assembly(float(el.energy.sum()), float(vol.sum()), gu_nodes, gv_nodes, grad_u_y,
                    grad_v_y, grad_u_s, band, h_ys, h_ss, v_target, grad_vt_s,
                    hess_vt_s, el.lm, el.lc, el.density.state)


def unconstrained(nn: int):
    """(rho_fixed, eta_fixed, needle) of ``nn`` nodes none of which is held or on the needle."""
    return np.full(nn, np.nan), np.full(nn, np.nan), np.zeros(nn, dtype=bool)


def contact_mesh(n_ab, n_be, n_ef, tip_ratio, strength=0.8, free_edge=False):
    """
    Substrate disc A-B, free membrane B-E, needle face E-F; s = (psi_B, psi_E).

    Node B (end of A-B) sits on the substrate with rho free; node E (start of E-F) is pinned
    at the needle edge (rho0, eta_N), or, with ``free_edge``, sits on the needle face with rho
    free (partial contact: the membrane touches a central disc of the face, whose edge E is a
    free boundary like B; admissible while rho_E <= rho0).  The discs carry only rho.
    """
    f_ab = graded_fractions(n_ab, "right", strength)
    f_be = graded_fractions(n_be, "both", strength)
    f_ef = graded_fractions(n_ef, "left", strength)
    nn = n_ab + n_be + n_ef + 1
    psi0 = np.zeros(nn)
    coef = np.zeros((nn, 2))
    i_b, i_e = n_ab, n_ab + n_be
    coef[: i_b + 1, 0] = f_ab
    coef[i_b: i_e + 1, 0] = 1.0 - f_be
    coef[i_b: i_e + 1, 1] = f_be
    psi0[i_e:] = np.pi * f_ef
    coef[i_e:, 1] = 1.0 - f_ef
    rho_fixed, eta_fixed, needle = unconstrained(nn)
    rho_fixed[0] = 0.0
    rho_fixed[-1] = 0.0
    if not free_edge:
        rho_fixed[i_e] = tip_ratio
    eta_fixed[: i_b + 1] = 0.0
    needle[i_e:] = True
    region = np.array([REGION_SUBSTRATE] * n_ab + [REGION_FREE] * n_be + [REGION_NEEDLE] * n_ef)
    node_region = np.array([REGION_SUBSTRATE] * (i_b + 1) + [REGION_FREE] * (n_be - 1)
                           + [REGION_NEEDLE] * (n_ef + 1))
    mesh = Mesh(psi0, coef, rho_fixed, eta_fixed, needle, region, node_region)
    mesh.i_b, mesh.i_e = i_b, i_e
    mesh.fractions = (f_ab, f_be, f_ef)
    mesh.free_edge = bool(free_edge)
    return mesh


def transfer(coarse, rho, eta, fine):
    """
    Node coordinates of a contact-mesh state interpolated onto another contact mesh (each
    region by its fractions), for mesh sequencing.
    """
    spans_c = ((0, coarse.i_b), (coarse.i_b, coarse.i_e), (coarse.i_e, coarse.n_nodes - 1))
    spans_f = ((0, fine.i_b), (fine.i_b, fine.i_e), (fine.i_e, fine.n_nodes - 1))
    rho_f = np.empty(fine.n_nodes)
    eta_f = np.empty(fine.n_nodes)
    for fc, ff, (a, b), (c, d) in zip(coarse.fractions, fine.fractions, spans_c, spans_f):
        rho_f[c: d + 1] = np.interp(ff, fc, rho[a: b + 1])
        eta_f[c: d + 1] = np.interp(ff, fc, eta[a: b + 1])
    return rho_f, eta_f


def free_sphere_mesh(n):
    """
    Uniform mesh of the whole meridian, no contact; the bottom pole is held at eta = 0
    (removes the rigid translation) and both poles on the axis.
    """
    nn = n + 1
    psi0 = np.linspace(0.0, np.pi, nn)
    rho_fixed = np.full(nn, np.nan)
    eta_fixed = np.full(nn, np.nan)
    rho_fixed[0] = rho_fixed[-1] = 0.0
    eta_fixed[0] = 0.0
    region = np.array([REGION_FREE] * n)
    return Mesh(psi0, np.zeros((nn, 0)), rho_fixed, eta_fixed, np.zeros(nn, dtype=bool),
                region, np.array([REGION_FREE] * nn))

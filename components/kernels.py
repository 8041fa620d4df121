"""Compiled kernels (numba) of the per-step math: the swarm and master laws, the arm's and the swarm's steps.

Each kernel computes what the numpy reference in ``components.controllers`` and
``components.phantom_omni`` computes, in scalar loops with no temporary arrays:
the same equations in the same order, so the two agree to rounding
(``tests/test_kernels.py``). This module is self-contained (numpy, numba and
math only): ``components.compiled`` loads it from a stable folder so that
numba's on-disk cache survives the fresh temporary folder each FMU runs from.

Task lists are encoded as an int array: row -> coordinate j for a centroid
task (20), -1 for the variance (22).
"""
import math

import numpy as np
from numba import njit

_OPTIONS = {"cache": True, "fastmath": False, "error_model": "numpy", "nogil": True}


@njit(**_OPTIONS)
def _band(u, R, r):
    """k(u), dk/du of the exact gradient of (24) for u = d^2; 0 outside r < d < R (tasks.avoidance_coefficients)."""
    R2, r2 = R * R, r * r
    if u < R2 and u > r2:
        den = u - r2
        c = 4.0 * (R2 - r2)
        return c * (u - R2) / den ** 3, c * (3.0 * R2 - 2.0 * u - r2) / den ** 4
    return 0.0, 0.0


@njit(**_OPTIONS)
def _mv(A, x, out):
    """out = A x."""
    for a in range(A.shape[0]):
        acc = 0.0
        for b in range(A.shape[1]):
            acc += A[a, b] * x[b]
        out[a] = acc


@njit(**_OPTIONS)
def _inv3(A, out):
    """out = A^-1 for a 3 x 3 matrix (adjugate over the determinant); returns the determinant."""
    a, b, c = A[0, 0], A[0, 1], A[0, 2]
    d, e, f = A[1, 0], A[1, 1], A[1, 2]
    g, h, i = A[2, 0], A[2, 1], A[2, 2]
    co0, co1, co2 = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * co0 + b * co1 + c * co2
    inv = 1.0 / det
    out[0, 0], out[0, 1], out[0, 2] = co0 * inv, (c * h - b * i) * inv, (b * f - c * e) * inv
    out[1, 0], out[1, 1], out[1, 2] = co1 * inv, (a * i - c * g) * inv, (c * d - a * f) * inv
    out[2, 0], out[2, 1], out[2, 2] = co2 * inv, (b * g - a * h) * inv, (a * e - b * d) * inv
    return det


# The swarm law's scalar constants, packed in this order by pack_swarm_constants (by name, so that no two can
# be swapped unnoticed) and read by these indices.
SWARM_CONSTANTS = ("alpha", "k_t", "k_s", "k_p", "k_d", "w_spread", "R_c", "r_c", "w_c", "rank_tol")
ALPHA, K_T, K_S, K_P, K_D, W_SPREAD, R_C, R_CC, W_C, RANK = range(len(SWARM_CONSTANTS))
M_TASKS = 3  # the law inverts J_r J_r^T as a 3 x 3 matrix (_inv3): three tasks, as the master's X_l has


def pack_swarm_constants(**values: float) -> np.ndarray:
    """The constants of swarm_law by name (every name of SWARM_CONSTANTS, no other)."""
    if set(values) != set(SWARM_CONSTANTS):
        raise KeyError(f"swarm_law takes exactly {SWARM_CONSTANTS}, got {tuple(values)}")
    return np.array([float(values[k]) for k in SWARM_CONSTANTS])


@njit(**_OPTIONS)
def _teleoperation(q, dq, tasks, r, X, J, dJ):
    """The teleoperation tasks (20), (22): X, J and dJ (tasks.teleoperation)."""
    rn, m = q.size, tasks.size
    n = rn // r
    mean = np.zeros(r)
    dmean = np.zeros(r)
    for i in range(n):
        for k in range(r):
            mean[k] += q[i * r + k]
            dmean[k] += dq[i * r + k]
    for k in range(r):
        mean[k] /= n
        dmean[k] /= n
    for row in range(m):
        j = tasks[row]
        if j >= 0:
            X[row] = mean[j]
            for i in range(n):
                J[row, i * r + j] = 1.0 / n
        else:
            acc = 0.0
            for c in range(rn):
                D = q[c] - mean[c % r]
                acc += D * D
                J[row, c] = (2.0 / rn) * D
                dJ[row, c] = (2.0 / rn) * (dq[c] - dmean[c % r])
            X[row] = acc / rn


@njit(**_OPTIONS)
def _task_errors(J, dq, alpha, X_l_d, dX_l_d, X, dX, e, de):
    """dX = J dq and the errors e = alpha X_l_d - X, de of its rate (SwarmLaw.evaluate)."""
    for row in range(X.size):
        acc = 0.0
        for c in range(dq.size):
            acc += J[row, c] * dq[c]
        dX[row] = acc
        e[row] = alpha * X_l_d[row] - X[row]
        de[row] = alpha * dX_l_d[row] - acc


@njit(**_OPTIONS)
def _pair(q, dq, r, i, j):
    """d(i, j)^2 and half its rate, (q_i - q_j) . (dq_i - dq_j)."""
    d2 = 0.0
    dd = 0.0
    for k in range(r):
        df = q[i * r + k] - q[j * r + k]
        d2 += df * df
        dd += df * (dq[i * r + k] - dq[j * r + k])
    return d2, dd


@njit(**_OPTIONS)
def _spread_terms(q, dq, r, cs, G, dG):
    """The spreading task (23), -cs sum_{i<j} d(i, j) with cs = 2 w_spread / (n (n - 1)), into G = grad f_a and
    its rate dG, each pair once (the pair's term enters i and, negated, j). Coincident robots contribute 0
    (AutonomousTasks.evaluate). Any r; the planar case has its own loop (_spread_planar)."""
    n = q.size // r
    gi = np.empty(r)
    dgi = np.empty(r)
    for i in range(n - 1):
        for k in range(r):
            gi[k] = 0.0
            dgi[k] = 0.0
        for j in range(i + 1, n):
            d2, dd = _pair(q, dq, r, i, j)
            inv_d = 1.0 / math.sqrt(d2) if d2 > 0.0 else 0.0
            w = -cs * inv_d
            w_rate = cs * inv_d ** 3 * dd
            for k in range(r):
                df = q[i * r + k] - q[j * r + k]
                g = w * df
                dg = w * (dq[i * r + k] - dq[j * r + k]) + w_rate * df
                gi[k] += g
                dgi[k] += dg
                G[j * r + k] -= g
                dG[j * r + k] -= dg
        for k in range(r):
            G[i * r + k] += gi[k]
            dG[i * r + k] += dgi[k]


# The planar spread loop may reassociate its sums (numba's fastmath "reassoc" only): that lets LLVM vectorize
# them, 2.4 ns a pair against 5.8 in order on this machine; the results move at the level of rounding.
_REASSOC = {**_OPTIONS, "fastmath": {"reassoc"}}


@njit(**_REASSOC)
def _spread_planar(q, dq, cs, G, dG):
    """_spread_terms for r = 2, in two vectorizable passes per robot i over j > i: the pair weights into
    buffers (no stores to the positions' arrays, so no aliasing), then the sums into i and j. A pair at one
    point (1/d infinite) is left to _spread_terms: returns False then, with G and dG untouched."""
    n = q.size // 2
    x, y, vx, vy = q[0::2].copy(), q[1::2].copy(), dq[0::2].copy(), dq[1::2].copy()
    gx, gy, hx, hy = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    w, wr = np.empty(n), np.empty(n)
    for i in range(n - 1):
        xi, yi, vxi, vyi = x[i], y[i], vx[i], vy[i]
        m = n - i - 1
        for t in range(m):
            j = i + 1 + t
            dx, dy = xi - x[j], yi - y[j]
            inv = 1.0 / math.sqrt(dx * dx + dy * dy)
            w[t] = -cs * inv
            wr[t] = cs * inv * inv * inv * (dx * (vxi - vx[j]) + dy * (vyi - vy[j]))
        ax, ay, bx, by = 0.0, 0.0, 0.0, 0.0
        for t in range(m):
            j = i + 1 + t
            dx, dy = xi - x[j], yi - y[j]
            g1, g2 = w[t] * dx, w[t] * dy
            h1, h2 = w[t] * (vxi - vx[j]) + wr[t] * dx, w[t] * (vyi - vy[j]) + wr[t] * dy
            ax += g1
            ay += g2
            bx += h1
            by += h2
            gx[j] -= g1
            gy[j] -= g2
            hx[j] -= h1
            hy[j] -= h2
        gx[i] += ax
        gy[i] += ay
        hx[i] += bx
        hy[i] += by
    for i in range(n):
        if not (math.isfinite(gx[i]) and math.isfinite(gy[i]) and math.isfinite(hx[i]) and math.isfinite(hy[i])):
            return False
    for i in range(n):
        G[2 * i] += gx[i]
        G[2 * i + 1] += gy[i]
        dG[2 * i] += hx[i]
        dG[2 * i + 1] += hy[i]
    return True


MAX_CELLS_PER_ROBOT = 4  # a cell list larger than this times the robots is coarsened (its cells made larger)


@njit(**_OPTIONS)
def _cells(q, r, h):
    """A uniform grid over the robots' bounding box, cells of side at least h (coarsened so that there are at
    most MAX_CELLS_PER_ROBOT n of them): (per-robot cell index, per-axis counts, the first robot of each cell,
    the next robot of the same cell, or -1). O(n) time and memory."""
    n = q.size // r
    lo = np.empty(r)
    span = np.empty(r)
    for k in range(r):
        a, b = np.inf, -np.inf
        for i in range(n):
            a = min(a, q[i * r + k])
            b = max(b, q[i * r + k])
        lo[k], span[k] = a, b - a
    widest = 0.0
    for k in range(r):
        widest = max(widest, span[k])
    side = max(h, 1e-9 * (1.0 + widest))  # h = 0 (no band): any side will do, the loop below sizes it
    while True:
        total = 1.0
        for k in range(r):
            total *= math.floor(span[k] / side) + 1.0
        if total <= MAX_CELLS_PER_ROBOT * n + 27:
            break
        side *= 1.5
    counts = np.empty(r, np.int64)
    for k in range(r):
        counts[k] = int(math.floor(span[k] / side)) + 1
    cell = np.empty(n, np.int64)
    head = np.full(int(total), -1, np.int64)
    nxt = np.empty(n, np.int64)
    for i in range(n):
        c = 0
        for k in range(r):
            c = c * counts[k] + min(int((q[i * r + k] - lo[k]) / side), counts[k] - 1)
        cell[i] = c
        nxt[i] = head[c]
        head[c] = i
    return cell, counts, head, nxt, side


@njit(**_OPTIONS)
def _collision_terms(q, dq, r, R_c, r_c, w_c, G, dG):
    """Collision avoidance (24) with d(i, j) into G and dG through a cell list of side >= R_c: only robots in
    neighbouring cells are paired, each pair once, O(n) at a fixed density. Returns the smallest squared
    distance among the pairs looked at and the cell side (a pair closer than the side is always looked at)."""
    n = q.size // r
    cell, counts, head, nxt, side = _cells(q, r, R_c)
    R2, closest = R_c * R_c, np.inf
    index = np.empty(r, np.int64)
    for i in range(n):
        c = cell[i]
        for k in range(r - 1, -1, -1):  # the cell's index along each axis
            index[k] = c % counts[k]
            c //= counts[k]
        for code in range(3 ** r):  # the 3^r cells around, the robot's own among them
            neighbour, inside, digits = 0, True, code
            for k in range(r):
                at = index[k] + digits % 3 - 1
                digits //= 3
                inside = inside and 0 <= at < counts[k]
                neighbour = neighbour * counts[k] + at
            if not inside:
                continue
            j = head[neighbour]
            while j >= 0:
                if j > i:
                    d2, dd = _pair(q, dq, r, i, j)
                    closest = min(closest, d2)
                    if d2 < R2 and w_c != 0.0:
                        kc, dkc = _band(d2, R_c, r_c)
                        w = w_c * kc
                        w_rate = w_c * 2.0 * dkc * dd
                        for k in range(r):
                            df = q[i * r + k] - q[j * r + k]
                            g = w * df
                            dg = w * (dq[i * r + k] - dq[j * r + k]) + w_rate * df
                            G[i * r + k] += g
                            dG[i * r + k] += dg
                            G[j * r + k] -= g
                            dG[j * r + k] -= dg
                j = nxt[j]
    return closest, side


@njit(**_OPTIONS)
def _closest_pair(q, r):
    """The smallest squared robot-robot distance over all pairs (when neither task above saw it)."""
    n = q.size // r
    closest = np.inf
    for i in range(n - 1):
        for j in range(i + 1, n):
            d2 = 0.0
            for k in range(r):
                df = q[i * r + k] - q[j * r + k]
                d2 += df * df
            closest = min(closest, d2)
    return closest


@njit(**_OPTIONS)
def _pair_terms(q, dq, r, w_spread, R_c, r_c, w_c, G, dG):
    """The pair tasks, (23) over all pairs and collision avoidance (24) through the cell list, into G = grad f_a
    and its rate dG; returns the smallest squared robot-robot distance (AutonomousTasks.evaluate): exact from
    the cell list when a pair lies closer than its side, else from a grid as coarse as the closest pair found,
    else (no two robots in neighbouring cells) over all pairs."""
    n = q.size // r
    if w_spread != 0.0 and n > 1:
        cs = w_spread * 2.0 / (n * (n - 1))
        if r != 2 or not _spread_planar(q, dq, cs, G, dG):
            _spread_terms(q, dq, r, cs, G, dG)
    closest, side = _collision_terms(q, dq, r, R_c, r_c, w_c, G, dG)
    if closest >= side * side:
        if math.isfinite(closest):
            closest = min(closest, _collision_terms(q, dq, r, math.sqrt(closest), 0.0, 0.0, G, dG)[0])
        else:
            closest = _closest_pair(q, r)
    return closest


@njit(**_OPTIONS)
def _obstacle_terms(q, dq, r, centres, R_o, r_o, w_o, G, dG, d_obstacle):
    """Obstacle avoidance (24) into G and dG; the nearest robot's distance to each obstacle into d_obstacle."""
    n = q.size // r
    for o in range(R_o.size):
        nearest = np.inf
        for i in range(n):
            do2 = 0.0
            ddo = 0.0
            for k in range(r):
                rel = q[i * r + k] - centres[o, k]
                do2 += rel * rel
                ddo += rel * dq[i * r + k]
            if do2 < nearest:
                nearest = do2
            ko, dko = _band(do2, R_o[o], r_o[o])
            ko *= w_o[o]
            dko *= w_o[o]
            for k in range(r):
                rel = q[i * r + k] - centres[o, k]
                G[i * r + k] += ko * rel
                dG[i * r + k] += 2.0 * dko * ddo * rel + ko * dq[i * r + k]
        d_obstacle[o] = math.sqrt(nearest)


@njit(**_OPTIONS)
def _gram_inverse(J, rank_tol, A_inv):
    """A_inv = (J J^T)^-1; False where J loses row rank: det(J J^T) <= rank_tol times its diagonal's product,
    the rule of tasks.gram_inverse (whose pseudo-inverse the caller then takes, through the numpy law)."""
    m = J.shape[0]
    A = np.zeros((m, m))
    for a in range(m):
        for b in range(m):
            acc = 0.0
            for c in range(J.shape[1]):
                acc += J[a, c] * J[b, c]
            A[a, b] = acc
    return _inv3(A, A_inv) > rank_tol * A[0, 0] * A[1, 1] * A[2, 2]


@njit(**_OPTIONS)
def _null_space_law(dq, th, th_base, half, Gamma, k, J, dJ, A_inv, e, de, G, dG, u, s, p, dtheta):
    """The null-space law (8) with psi = -G, its exact rate, the adaptive update (13) and the torque (11);
    half > 0: th = th_base + half dtheta first (the trapezoidal rule's second half, dtheta not depending on th)."""
    rn, m = dq.size, e.size
    k_t, k_s, k_p, k_d = k[K_T], k[K_S], k[K_P], k[K_D]
    rhs = np.empty(m)
    _mv(J, G, rhs)  # J psi = -J G
    for a in range(m):
        rhs[a] += k_t * e[a]
    z = np.empty(m)
    _mv(A_inv, rhs, z)
    v = np.empty(rn)
    dJt_z = np.empty(rn)
    for c in range(rn):
        acc = 0.0
        dacc = 0.0
        for a in range(m):
            acc += J[a, c] * z[a]
            dacc += dJ[a, c] * z[a]
        v[c] = acc - G[c]
        dJt_z[c] = dacc
    # w2 = k_t de - dJ psi - J dpsi - dJ Jt_z - J dJt_z, with Jt_z = v - psi = v + G
    w2 = np.empty(m)
    for a in range(m):
        acc = k_t * de[a]
        for c in range(rn):
            acc += dJ[a, c] * G[c] + J[a, c] * dG[c] - dJ[a, c] * (v[c] + G[c]) - J[a, c] * dJt_z[c]
        w2[a] = acc
    y = np.empty(m)
    _mv(A_inv, w2, y)
    for c in range(rn):
        acc = 0.0
        for a in range(m):
            acc += J[a, c] * y[a]
        a_c = dJt_z[c] + acc - dG[c]
        s[c] = dq[c] - v[c]
        dtheta[c] = -Gamma[c] * (a_c * s[c])
        dtheta[rn + c] = -Gamma[rn + c] * (v[c] * s[c])
        if half != 0.0:
            th[c] = th_base[c] + half * dtheta[c]
            th[rn + c] = th_base[rn + c] + half * dtheta[rn + c]
        u[c] = a_c * th[c] + v[c] * th[rn + c] - k_s * s[c]
    _mv(J, s, p)
    for c in range(rn):
        acc = 0.0
        for a in range(m):
            acc += J[a, c] * (k_d * de[a] - k_p * p[a])
        u[c] += acc


@njit(**_OPTIONS)
def _swarm_terms(q, dq, rate_dq, tasks, r, k, centres, R_o, r_o, w_o, X_l_d, dX_l_d, X, dX, e, d_obstacle):
    """What both swarm laws start from: X, J, dJ (into X, and returned), dX, e, de, G = grad f_a and its rate
    along rate_dq, (J J^T)^-1 and the smallest squared robot-robot distance; that distance -1 where the law
    must fall back on numpy (tasks not M_TASKS, a position not finite, J losing row rank)."""
    rn, m = q.size, tasks.size
    J = np.zeros((m, rn))
    dJ = np.zeros((m, rn))
    de = np.empty(m)
    G = np.zeros(rn)
    dG = np.zeros(rn)
    A_inv = np.empty((3, 3))
    if m != M_TASKS:
        return -1.0, J, dJ, de, G, dG, A_inv
    for c in range(rn):
        if not math.isfinite(q[c]):  # no cell of the grid to put it in: the numpy law reports it
            return -1.0, J, dJ, de, G, dG, A_inv
    _teleoperation(q, dq, tasks, r, X, J, dJ)
    _task_errors(J, dq, k[ALPHA], X_l_d, dX_l_d, X, dX, e, de)
    closest = _pair_terms(q, rate_dq, r, k[W_SPREAD], k[R_C], k[R_CC], k[W_C], G, dG)
    _obstacle_terms(q, rate_dq, r, centres, R_o, r_o, w_o, G, dG, d_obstacle)
    if not _gram_inverse(J, k[RANK], A_inv):
        return -1.0, J, dJ, de, G, dG, A_inv
    return closest, J, dJ, de, G, dG, A_inv


@njit(**_OPTIONS)
def swarm_law(q, dq, X_l_d, dX_l_d, th, Gamma, tasks, r, k, centres, R_o, r_o, w_o, u, X, dX, e, s, p, dtheta,
              d_obstacle, th_base, half):
    """The swarm law of SwarmLaw.evaluate into the output arrays, section by section as there; returns the
    smallest robot-robot distance, or -1 (outputs incomplete: the caller evaluates SwarmLaw.evaluate) where
    J_r loses row rank or the tasks are not M_TASKS.

    q, dq (rn); X_l_d, dX_l_d (m); th, Gamma (2 rn); tasks (m, int); k: pack_swarm_constants(...);
    centres (n_o x r); R_o, r_o, w_o (n_o). Outputs: u, s (rn); X, dX, e, p (m); dtheta (2 rn); d_obstacle (n_o).
    half > 0: th (an output then) = th_base + half dtheta, the estimate of a trapezoidal step of (13) that ends now.
    """
    closest, J, dJ, de, G, dG, A_inv = _swarm_terms(q, dq, dq, tasks, r, k, centres, R_o, r_o, w_o, X_l_d, dX_l_d,
                                                    X, dX, e, d_obstacle)
    if closest < 0.0:
        return -1.0
    _null_space_law(dq, th, th_base, half, Gamma, k, J, dJ, A_inv, e, de, G, dG, u, s, p, dtheta)
    return math.sqrt(closest)


@njit(**_OPTIONS)
def swarm_law_jacobian(q, dq, X_l_d, dX_l_d, th, Gamma, tasks, r, k, centres, R_o, r_o, w_o, u, K):
    """K (rn x 2 rn) = du/d(q, dq) by forward differences of swarm_law at (q, dq), whose u is given, each state
    moved by 1.5e-8 max(1, |x|), th held (the SwarmController's interface Jacobian); returns 0, or -1 (K
    incomplete: the caller differentiates SwarmLaw.evaluate) where swarm_law declines at a moved state."""
    rn, m = q.size, X_l_d.size
    qm, dqm = q.copy(), dq.copy()
    um, sm, dtheta = np.empty(rn), np.empty(rn), np.empty(2 * rn)
    X, dX, e, p = np.empty(m), np.empty(m), np.empty(m), np.empty(m)
    d_obstacle = np.empty(R_o.size)
    for j in range(2 * rn):
        moved = qm if j < rn else dqm
        i = j if j < rn else j - rn
        value = moved[i]
        step = 1.5e-8 * max(1.0, abs(value))
        moved[i] = value + step
        if swarm_law(qm, dqm, X_l_d, dX_l_d, th, Gamma, tasks, r, k, centres, R_o, r_o, w_o, um, X, dX, e, sm, p,
                     dtheta, d_obstacle, th, 0.0) < 0.0:
            return -1.0
        moved[i] = value
        for row in range(rn):
            K[row, j] = (um[row] - u[row]) / step
    return 0.0


@njit(**_OPTIONS)
def _arm_kinematics(q, dq, l1, l2, J, dJ):
    """J_l and dJ_l/dt along dq (phantom_omni.J_l, dJ_l); returns f_l(q) as a tuple."""
    s1, c1 = math.sin(q[0]), math.cos(q[0])
    s2, c2 = math.sin(q[1]), math.cos(q[1])
    s3, c3 = math.sin(q[2]), math.cos(q[2])
    d1, d2, d3 = dq[0], dq[1], dq[2]
    reach = l1 * c2 + l2 * s3
    dreach = -l1 * s2 * d2 + l2 * c3 * d3
    J[0, 0], J[0, 1], J[0, 2] = -c1 * reach, l1 * s1 * s2, -l2 * s1 * c3
    J[1, 0], J[1, 1], J[1, 2] = 0.0, l1 * c2, l2 * s3
    J[2, 0], J[2, 1], J[2, 2] = -s1 * reach, -l1 * c1 * s2, l2 * c1 * c3
    dJ[0, 0] = s1 * d1 * reach - c1 * dreach
    dJ[0, 1] = l1 * (c1 * d1 * s2 + s1 * c2 * d2)
    dJ[0, 2] = -l2 * (c1 * d1 * c3 - s1 * s3 * d3)
    dJ[1, 0], dJ[1, 1], dJ[1, 2] = 0.0, -l1 * s2 * d2, l2 * c3 * d3
    dJ[2, 0] = -c1 * d1 * reach - s1 * dreach
    dJ[2, 1] = -l1 * (-s1 * d1 * s2 + c1 * c2 * d2)
    dJ[2, 2] = l2 * (-s1 * d1 * c3 - c1 * s3 * d3)
    return -s1 * reach, l2 - l2 * c3 + l1 * s2, -l1 + c1 * reach


@njit(**_OPTIONS)
def _regressor(q, dq, xi, dxi, Y):
    """Y_l(q, dq, xi, dxi) (phantom_omni.Y_l) into Y (3 x 8, zeroed here)."""
    s2, c2 = math.sin(q[1]), math.cos(q[1])
    s3, c3 = math.sin(q[2]), math.cos(q[2])
    s32, c32 = math.sin(q[2] - q[1]), math.cos(q[2] - q[1])
    d1, d2, d3 = dq[0], dq[1], dq[2]
    x1, x2, x3 = xi[0], xi[1], xi[2]
    a1, a2, a3 = dxi[0], dxi[1], dxi[2]
    Y[:, :] = 0.0
    w12 = d2 * x1 + d1 * x2
    w13 = d3 * x1 + d1 * x3
    Y[0, 0] = a1
    Y[0, 1] = c2 ** 2 * a1 - s2 * c2 * w12
    Y[0, 2] = s3 ** 2 * a1 + s3 * c3 * w13
    Y[0, 3] = 2.0 * c2 * s3 * a1 - s2 * s3 * w12 + c2 * c3 * w13
    Y[1, 1] = s2 * c2 * d1 * x1
    Y[1, 3] = s32 * a3 + s2 * s3 * d1 * x1 + c32 * d3 * x3
    Y[1, 4] = a2
    Y[1, 6] = c2
    Y[2, 2] = -s3 * c3 * d1 * x1
    Y[2, 3] = s32 * a2 - c2 * c3 * d1 * x1 - c32 * d2 * x2
    Y[2, 5] = a3
    Y[2, 7] = s3


@njit(**_OPTIONS)
def master_law(q, dq, X_r_d, dX_r_d, th, alpha, k_t, k_s, k_p, k_d, Gamma, l1, l2, u, e, s, p, dtheta, th_base, half):
    """The master law of MasterLaw.evaluate into u, e, s, p, dtheta; returns det J_l (the caller refuses ~0).
    half > 0: th (an output then) = th_base + half dtheta, as swarm_law."""
    J = np.empty((3, 3))
    dJ = np.empty((3, 3))
    J_inv = np.empty((3, 3))
    Y = np.empty((3, 8))
    x = _arm_kinematics(q, dq, l1, l2, J, dJ)
    det = -l1 * l2 * (l1 * math.cos(q[1]) + l2 * math.sin(q[2])) * math.cos(q[1] - q[2])  # phantom_omni.det_J_l
    if det == 0.0:
        return det
    _inv3(J, J_inv)
    de = np.empty(3)
    for a in range(3):
        dX = J[a, 0] * dq[0] + J[a, 1] * dq[1] + J[a, 2] * dq[2]
        e[a] = X_r_d[a] / alpha - x[a]
        de[a] = dX_r_d[a] / alpha - dX
    v = np.empty(3)
    for a in range(3):
        v[a] = J_inv[a, 0] * k_t * e[0] + J_inv[a, 1] * k_t * e[1] + J_inv[a, 2] * k_t * e[2]
    rate = np.empty(3)
    for a in range(3):
        rate[a] = k_t * de[a] - (dJ[a, 0] * v[0] + dJ[a, 1] * v[1] + dJ[a, 2] * v[2])
    acc = np.empty(3)
    for a in range(3):
        acc[a] = J_inv[a, 0] * rate[0] + J_inv[a, 1] * rate[1] + J_inv[a, 2] * rate[2]
    for a in range(3):
        s[a] = dq[a] - v[a]
    for a in range(3):
        p[a] = J[a, 0] * s[0] + J[a, 1] * s[1] + J[a, 2] * s[2]
    _regressor(q, dq, v, acc, Y)
    for b in range(8):
        dtheta[b] = -Gamma[b] * (Y[0, b] * s[0] + Y[1, b] * s[1] + Y[2, b] * s[2])
        if half != 0.0:
            th[b] = th_base[b] + half * dtheta[b]
    for a in range(3):
        y = 0.0
        for b in range(8):
            y += Y[a, b] * th[b]
        f = 0.0
        for b in range(3):
            f += J[b, a] * (k_d * de[b] - k_p * p[b])
        u[a] = y - k_s * s[a] + f
    return det


@njit(**_OPTIONS)
def _arm_rhs(x, u, F, th, l1, l2, out):
    """phantom_omni.state_derivative into out."""
    q1, q2, q3, d1, d2, d3 = x[0], x[1], x[2], x[3], x[4], x[5]
    s1, c1 = math.sin(q1), math.cos(q1)
    s2, c2 = math.sin(q2), math.cos(q2)
    s3, c3 = math.sin(q3), math.cos(q3)
    s32, c32 = math.sin(q3 - q2), math.cos(q3 - q2)
    reach = l1 * c2 + l2 * s3
    tau1 = u[0] - reach * (c1 * F[0] + s1 * F[2])
    tau2 = u[1] + l1 * (s1 * s2 * F[0] + c2 * F[1] - c1 * s2 * F[2])
    tau3 = u[2] + l2 * (-s1 * c3 * F[0] + s3 * F[1] + c1 * c3 * F[2])
    a = th[1] * s2 * c2 + th[3] * s2 * s3
    b = th[2] * s3 * c3 + th[3] * c2 * c3
    k = th[3] * c32
    r1 = tau1 - (-2.0 * a * d1 * d2 + 2.0 * b * d1 * d3)
    r2 = tau2 - (a * d1 * d1 + k * d3 * d3) - th[6] * c2
    r3 = tau3 - (-b * d1 * d1 - k * d2 * d2) - th[7] * s3
    m11 = th[0] + th[1] * c2 * c2 + th[2] * s3 * s3 + 2.0 * th[3] * c2 * s3
    m23 = th[3] * s32
    det = th[4] * th[5] - m23 * m23
    out[0], out[1], out[2] = d1, d2, d3
    out[3] = r1 / m11
    out[4] = (th[5] * r2 - m23 * r3) / det
    out[5] = (th[4] * r3 - m23 * r2) / det


@njit(**_OPTIONS)
def _moved(a, da, d2a, s, out):
    """out = a + da s + d2a s^2/2: an input's polynomial at s into the step."""
    for i in range(3):
        out[i] = a[i] + da[i] * s + 0.5 * d2a[i] * s * s


@njit(**_OPTIONS)
def arm_rk4(x, u, du, d2u, F, dF, d2F, th, l1, l2, h, n):
    """n classical RK4 sub-steps of h/n of the arm (1) in x (integrators.rk4_integrate), u_l and F_l their
    polynomials over the step, a + da s + d2a s^2/2, at each stage's time (zero rates: held)."""
    dt = h / n
    k1, k2, k3, k4, y = np.empty(6), np.empty(6), np.empty(6), np.empty(6), np.empty(6)
    us, Fs = np.empty(3), np.empty(3)
    for j in range(n):
        s = j * dt
        _moved(u, du, d2u, s, us)
        _moved(F, dF, d2F, s, Fs)
        _arm_rhs(x, us, Fs, th, l1, l2, k1)
        for i in range(6):
            y[i] = x[i] + 0.5 * dt * k1[i]
        _moved(u, du, d2u, s + 0.5 * dt, us)
        _moved(F, dF, d2F, s + 0.5 * dt, Fs)
        _arm_rhs(y, us, Fs, th, l1, l2, k2)
        for i in range(6):
            y[i] = x[i] + 0.5 * dt * k2[i]
        _arm_rhs(y, us, Fs, th, l1, l2, k3)
        for i in range(6):
            y[i] = x[i] + dt * k3[i]
        _moved(u, du, d2u, s + dt, us)
        _moved(F, dF, d2F, s + dt, Fs)
        _arm_rhs(y, us, Fs, th, l1, l2, k4)
        for i in range(6):
            x[i] = x[i] + (dt / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit(**_OPTIONS)
def arm_outputs(x, l1, l2, q, dq, X, dX):
    """q_l, dq_l, X_l = f_l(q_l) and dX_l = J_l dq_l from the arm's state x = [q_l, dq_l] (eq. (2))."""
    for i in range(3):
        q[i] = x[i]
        dq[i] = x[3 + i]
    s1, c1 = math.sin(x[0]), math.cos(x[0])
    s2, c2 = math.sin(x[1]), math.cos(x[1])
    s3, c3 = math.sin(x[2]), math.cos(x[2])
    reach = l1 * c2 + l2 * s3
    X[0], X[1], X[2] = -s1 * reach, l2 - l2 * c3 + l1 * s2, -l1 + c1 * reach
    d1, d2, d3 = x[3], x[4], x[5]
    dX[0] = -c1 * reach * d1 + l1 * s1 * s2 * d2 - l2 * s1 * c3 * d3
    dX[1] = l1 * c2 * d2 + l2 * s3 * d3
    dX[2] = -s1 * reach * d1 - l1 * c1 * s2 * d2 + l2 * c1 * c3 * d3


@njit(**_OPTIONS)
def zoh_step(q, dq, u_r, u_e, du_r, du_e, d2u_r, d2u_e, terms):
    """The swarm (4) over one step, in place, exactly for u = u_r + u_e moving as u + du s + d2u s^2/2 (rates
    zero: held); terms: swarm.ZohSwarm.terms(h), the rows p11, p12, p21, p22, g1, g2, then the rates' q1, d1,
    q2, d2 (swarm.ZohSwarm.step)."""
    for i in range(q.size):
        u, du, d2u = u_r[i] + u_e[i], du_r[i] + du_e[i], d2u_r[i] + d2u_e[i]
        qi, dqi = q[i], dq[i]
        q[i] = terms[0, i] * qi + terms[1, i] * dqi + terms[4, i] * u + (terms[6, i] * du + terms[8, i] * d2u)
        dq[i] = terms[2, i] * qi + terms[3, i] * dqi + terms[5, i] * u + (terms[7, i] * du + terms[9, i] * d2u)


@njit(**_OPTIONS)
def add_scaled(y, a, x):
    """y += a x in place (the adaptive update (13) over a step: Theta_hat += h dtheta)."""
    for i in range(y.size):
        y[i] += a * x[i]


@njit(**_OPTIONS)
def pd_swarm_law(q, dq, X_l_d, F_c, tasks, r, k, K, B, K_n, centres, R_o, r_o, w_o, u, X, dX, e, d_obstacle):
    """The P+d swarm law of pd.PdSwarmLaw.evaluate into u, X, dX, e and d_obstacle: J_r^T (K e - B dX + F_c)
    + K_n (I - J_r^+ J_r)(-G - dq) with G = grad f_a. k: pack_swarm_constants(...) (alpha and the autonomous
    tasks' constants are read; the adaptive gains not). Returns the smallest robot-robot distance, or -1 where
    swarm_law would (the caller evaluates the numpy law)."""
    rn, m = q.size, tasks.size
    closest, J, _, _, G, _, A_inv = _swarm_terms(q, dq, np.zeros(rn), tasks, r, k, centres, R_o, r_o, w_o, X_l_d,
                                                 X_l_d, X, dX, e, d_obstacle)  # no rates: P+d has none
    if closest < 0.0:
        return -1.0
    w = np.empty(rn)
    for c in range(rn):
        w[c] = K_n * (-G[c] - dq[c])
    Jw = np.empty(m)
    _mv(J, w, Jw)
    z = np.empty(m)
    _mv(A_inv, Jw, z)
    for row in range(m):
        z[row] = K * e[row] - B[row] * dX[row] + F_c[row] - z[row]  # task force minus the range part of w
    for c in range(rn):
        acc = w[c]
        for row in range(m):
            acc += J[row, c] * z[row]
        u[c] = acc
    return math.sqrt(closest)

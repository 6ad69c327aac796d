"""The compiled tree search behind CC-RRT* and CC-RRT (paper section 4, Algorithm 1).

Algorithm 1 as printed has slips: line 13 adds the edge (q_nearest, q_new) where the intended
RRT* (Karaman & Frazzoli 2011, Alg. 6) connects q_new to q_min, the cheapest feasible parent, and
line 17 is garbled; the intended rewiring removes (q_parent, q_near) and adds (q_new, q_near). This
module implements the intended RRT*: choose the cheapest collision-free parent among Near, then
rewire every near node whose cost falls through q_new, with Near of radius
min(gamma (log n / n)^(1/d), eta), d = 2.

With moving obstacles a node's arrival time is its path length / cruise speed, and a rewire moves
the arrival times of the whole subtree below the rewired node. Every edge of that subtree is
re-checked at its new times, and the rewire is refused if any fails, so every edge of the tree is
feasible at the times it would be flown. Costs (Eq. 5: time to goal plus the clearance penalty)
are seconds.

Everything here is compiled with numba: a pure-numpy RRT* managed about 3 000 iterations per
second on this machine, well below the 30 000 target, because each iteration does dozens of tiny
array operations whose call overhead dominates.

Nearest and Near use a uniform grid over the bounds whose cell size follows the Near radius (the
grid is rebuilt each time the tree doubles), so both cost O(1) expected per query.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from planner.risk import clearance_penalty, edge_free_arrays

# Indices into the integer and float state vectors of a tree.
I_NODES, I_GOALS, I_ITERS, I_REBUILT, I_NCX, I_NCY, I_FIRST_ITER, I_REWIRES = range(8)
F_CELL, F_BEST = range(2)
MAX_CELLS = 1 << 18


@njit(cache=True, nogil=True)
def seed_rng(seed: int) -> None:
    """Seed numba's generator (separate from numpy's) so a run is reproducible."""
    np.random.seed(seed)


@njit(cache=True, nogil=True, inline="always")
def _cell_xy(x, y, lo, hc, ncx, ncy):
    cx = min(max(int((x - lo[0]) / hc), 0), ncx - 1)
    cy = min(max(int((y - lo[1]) / hc), 0), ncy - 1)
    return cx, cy


@njit(cache=True, nogil=True)
def _rebuild_grid(pos, ints, flt, lo, hi, head, nxt, hc):
    w = hi[0] - lo[0]
    h = hi[1] - lo[1]
    hc = max(hc, math.sqrt(w * h / MAX_CELLS) * 1.001)
    ncx = max(1, int(math.ceil(w / hc)))
    ncy = max(1, int(math.ceil(h / hc)))
    head[: ncx * ncy] = -1
    for i in range(ints[I_NODES]):
        cx, cy = _cell_xy(pos[i, 0], pos[i, 1], lo, hc, ncx, ncy)
        c = cy * ncx + cx
        nxt[i] = head[c]
        head[c] = i
    ints[I_NCX] = ncx
    ints[I_NCY] = ncy
    ints[I_REBUILT] = ints[I_NODES]
    flt[F_CELL] = hc


@njit(cache=True, nogil=True)
def _nearest(x, y, pos, ints, flt, lo, head, nxt):
    hc = flt[F_CELL]
    ncx = ints[I_NCX]
    ncy = ints[I_NCY]
    cx, cy = _cell_xy(x, y, lo, hc, ncx, ncy)
    best = -1
    best_d2 = np.inf
    ring = 0
    max_ring = max(ncx, ncy)
    while ring <= max_ring:
        for gy in range(cy - ring, cy + ring + 1):
            if gy < 0 or gy >= ncy:
                continue
            on_edge_row = gy == cy - ring or gy == cy + ring
            step = 1 if on_edge_row else 2 * ring
            gx = cx - ring
            while gx <= cx + ring:
                if 0 <= gx < ncx:
                    i = head[gy * ncx + gx]
                    while i >= 0:
                        d2 = (pos[i, 0] - x) ** 2 + (pos[i, 1] - y) ** 2
                        if d2 < best_d2:
                            best_d2 = d2
                            best = i
                        i = nxt[i]
                if step == 0:
                    break
                gx += step
        # Every node outside the rings searched so far is at least ring * hc away.
        if best >= 0 and best_d2 <= (ring * hc) ** 2:
            break
        ring += 1
    return best


@njit(cache=True, nogil=True)
def _near(x, y, rad, pos, ints, flt, lo, head, nxt, out):
    hc = flt[F_CELL]
    ncx = ints[I_NCX]
    ncy = ints[I_NCY]
    cx0, cy0 = _cell_xy(x - rad, y - rad, lo, hc, ncx, ncy)
    cx1, cy1 = _cell_xy(x + rad, y + rad, lo, hc, ncx, ncy)
    r2 = rad * rad
    k = 0
    for gy in range(cy0, cy1 + 1):
        for gx in range(cx0, cx1 + 1):
            i = head[gy * ncx + gx]
            while i >= 0:
                if (pos[i, 0] - x) ** 2 + (pos[i, 1] - y) ** 2 <= r2 and k < out.shape[0]:
                    out[k] = i
                    k += 1
                i = nxt[i]
    return k


@njit(cache=True, nogil=True)
def goal_entry(ax, ay, bx, by, gx, gy, rad):
    """Fraction s in [0, 1] of the first point of segment a-b inside the goal disk, or -1."""
    dx = bx - ax
    dy = by - ay
    fx = ax - gx
    fy = ay - gy
    c = fx * fx + fy * fy - rad * rad
    if c <= 0.0:
        return 0.0
    a = dx * dx + dy * dy
    b = fx * dx + fy * dy
    if a == 0.0 or b >= 0.0:
        return -1.0
    disc = b * b - a * c
    if disc < 0.0:
        return -1.0
    s = (-b - math.sqrt(disc)) / a
    return s if s <= 1.0 else -1.0


@njit(cache=True, nogil=True)
def _edge_cost(ax, ay, bx, by, ta, speed, st_cen, st_shp, mv_cen, mv_shp, dt, pen_w, pen_s):
    length = math.hypot(bx - ax, by - ay)
    tb = ta + length / speed
    return length / speed + clearance_penalty(
        ax, ay, bx, by, ta, tb, st_cen, st_shp, mv_cen, mv_shp, dt, pen_w, pen_s
    )


@njit(cache=True, nogil=True)
def _link(child, parent_id, parent, child_head, sib_next):
    parent[child] = parent_id
    sib_next[child] = child_head[parent_id]
    child_head[parent_id] = child


@njit(cache=True, nogil=True)
def _unlink(child, parent, child_head, sib_next):
    p = parent[child]
    if child_head[p] == child:
        child_head[p] = sib_next[child]
        return
    i = child_head[p]
    while sib_next[i] != child:
        i = sib_next[i]
    sib_next[i] = sib_next[child]


@njit(cache=True, nogil=True)
def best_goal_cost(pos, parent, cost, goals, n_goals, goal, goal_radius, speed):
    """(node, cost to the goal region) of the cheapest goal node, cut where its edge enters."""
    best = -1
    best_c = np.inf
    for k in range(n_goals):
        g = goals[k]
        p = parent[g]
        if p < 0:
            return g, 0.0
        s = goal_entry(pos[p, 0], pos[p, 1], pos[g, 0], pos[g, 1], goal[0], goal[1], goal_radius)
        if s < 0.0:
            # A rewire gave this node a parent whose edge no longer meets the goal region.
            continue
        c = cost[p] + s * (cost[g] - cost[p])
        if c < best_c:
            best_c = c
            best = g
    return best, best_c


@njit(cache=True, nogil=True)
def _reparent(
    node,
    new_parent,
    new_cost,
    new_len,
    pos,
    parent,
    cost,
    length,
    child_head,
    sib_next,
    stack,
    buf_node,
    buf_cost,
    buf_len,
    speed,
    st_cen,
    st_shp,
    st_rad,
    mv_cen,
    mv_shp,
    mv_rad,
    dt,
    pen_w,
    pen_s,
    recheck,
):
    """Move ``node`` under ``new_parent``; re-check its subtree at the new times if ``recheck``."""
    d_len = new_len - length[node]
    d_cost = new_cost - cost[node]
    buf_node[0] = node
    buf_cost[0] = new_cost
    buf_len[0] = new_len
    m = 1
    stack[0] = 0
    top = 1
    while top > 0:
        top -= 1
        k = stack[top]
        u = buf_node[k]
        c = child_head[u]
        while c >= 0:
            if recheck:
                tu = buf_len[k] / speed
                lc = buf_len[k] + math.hypot(pos[c, 0] - pos[u, 0], pos[c, 1] - pos[u, 1])
                if not edge_free_arrays(
                    pos[u, 0],
                    pos[u, 1],
                    pos[c, 0],
                    pos[c, 1],
                    tu,
                    lc / speed,
                    st_cen,
                    st_shp,
                    st_rad,
                    mv_cen,
                    mv_shp,
                    mv_rad,
                    dt,
                ):
                    return False
                buf_cost[m] = buf_cost[k] + _edge_cost(
                    pos[u, 0],
                    pos[u, 1],
                    pos[c, 0],
                    pos[c, 1],
                    tu,
                    speed,
                    st_cen,
                    st_shp,
                    mv_cen,
                    mv_shp,
                    dt,
                    pen_w,
                    pen_s,
                )
                buf_len[m] = lc
            else:
                buf_cost[m] = cost[c] + d_cost
                buf_len[m] = length[c] + d_len
            buf_node[m] = c
            stack[top] = m
            top += 1
            m += 1
            c = sib_next[c]
    _unlink(node, parent, child_head, sib_next)
    _link(node, new_parent, parent, child_head, sib_next)
    for k in range(m):
        cost[buf_node[k]] = buf_cost[k]
        length[buf_node[k]] = buf_len[k]
    return True


@njit(cache=True, nogil=True)
def _sample(lo, hi, start, goal, goal_radius, goal_bias, informed, c_best_len, out):
    if c_best_len < np.inf and informed:
        # Informed sampling (Gammell et al. 2014): uniform in the ellipse of points y with
        # |s - y| + |y - g| <= c_best + goal_radius, the only ones that can improve the path.
        c_max = c_best_len + goal_radius
        dx = goal[0] - start[0]
        dy = goal[1] - start[1]
        c_min = math.hypot(dx, dy)
        a = 0.5 * c_max
        b = 0.5 * math.sqrt(max(c_max * c_max - c_min * c_min, 0.0))
        ux = dx / c_min if c_min > 0.0 else 1.0
        uy = dy / c_min if c_min > 0.0 else 0.0
        for _ in range(100):
            rr = math.sqrt(np.random.random())
            th = 2.0 * math.pi * np.random.random()
            ex = a * rr * math.cos(th)
            ey = b * rr * math.sin(th)
            x = 0.5 * (start[0] + goal[0]) + ux * ex - uy * ey
            y = 0.5 * (start[1] + goal[1]) + uy * ex + ux * ey
            if lo[0] <= x <= hi[0] and lo[1] <= y <= hi[1]:
                out[0] = x
                out[1] = y
                return
    if np.random.random() < goal_bias:
        rr = goal_radius * math.sqrt(np.random.random())
        th = 2.0 * math.pi * np.random.random()
        out[0] = goal[0] + rr * math.cos(th)
        out[1] = goal[1] + rr * math.sin(th)
        return
    out[0] = lo[0] + (hi[0] - lo[0]) * np.random.random()
    out[1] = lo[1] + (hi[1] - lo[1]) * np.random.random()


@njit(cache=True, nogil=True)
def _near_gamma(gamma, lo, hi, start, goal, goal_radius, informed, c_best_len):
    """gamma scaled to the measure of the set still sampled: the informed ellipse once a solution
    exists (as in Informed RRT*, Gammell et al. 2014), since mu(X_free) enters gamma as its root."""
    if not informed or c_best_len == np.inf:
        return gamma
    c_max = c_best_len + goal_radius
    c_min = math.hypot(goal[0] - start[0], goal[1] - start[1])
    area_ell = 0.25 * math.pi * c_max * math.sqrt(max(c_max * c_max - c_min * c_min, 0.0))
    area_box = (hi[0] - lo[0]) * (hi[1] - lo[1])
    return gamma * math.sqrt(min(area_ell, area_box) / area_box)


@njit(cache=True, nogil=True)
def run_iterations(
    n_iter,
    stop_on_first,
    rrtstar,
    informed,
    lo,
    hi,
    start,
    goal,
    goal_radius,
    goal_bias,
    eta,
    gamma,
    speed,
    pen_w,
    pen_s,
    st_cen,
    st_shp,
    st_rad,
    mv_cen,
    mv_shp,
    mv_rad,
    dt,
    pos,
    parent,
    cost,
    length,
    child_head,
    sib_next,
    goals,
    head,
    nxt,
    ints,
    flt,
    near_buf,
    near_cost,
    stack,
    buf_node,
    buf_cost,
    buf_len,
):
    """Grow the tree by up to ``n_iter`` iterations; return early on the first solution if asked.

    Arrays ``pos``..``flt`` are the tree's state and are updated in place, so successive calls
    continue the same search (the driver calls this in chunks to honour a wall-clock budget).
    """
    sample = np.empty(2)
    cap = pos.shape[0]
    recheck = mv_cen.shape[0] > 0
    had_solution = ints[I_GOALS] > 0
    for _ in range(n_iter):
        n = ints[I_NODES]
        if n >= cap:
            return
        ints[I_ITERS] += 1
        _sample(lo, hi, start, goal, goal_radius, goal_bias, informed, flt[F_BEST] * speed, sample)
        near_i = _nearest(sample[0], sample[1], pos, ints, flt, lo, head, nxt)
        dx = sample[0] - pos[near_i, 0]
        dy = sample[1] - pos[near_i, 1]
        dist = math.hypot(dx, dy)
        if dist < 1e-12:
            continue
        if dist > eta:
            dx *= eta / dist
            dy *= eta / dist
        nx = pos[near_i, 0] + dx
        ny = pos[near_i, 1] + dy
        t_near = length[near_i] / speed
        if not edge_free_arrays(
            pos[near_i, 0],
            pos[near_i, 1],
            nx,
            ny,
            t_near,
            t_near + math.hypot(dx, dy) / speed,
            st_cen,
            st_shp,
            st_rad,
            mv_cen,
            mv_shp,
            mv_rad,
            dt,
        ):
            continue
        best_p = near_i
        best_c = cost[near_i] + _edge_cost(
            pos[near_i, 0],
            pos[near_i, 1],
            nx,
            ny,
            t_near,
            speed,
            st_cen,
            st_shp,
            mv_cen,
            mv_shp,
            dt,
            pen_w,
            pen_s,
        )
        k_near = 0
        if rrtstar:
            rn = min(
                _near_gamma(gamma, lo, hi, start, goal, goal_radius, informed, flt[F_BEST] * speed)
                * math.sqrt(math.log(n + 1) / (n + 1)),
                eta,
            )
            k_near = _near(nx, ny, rn, pos, ints, flt, lo, head, nxt, near_buf)
            for k in range(k_near):
                q = near_buf[k]
                near_cost[k] = cost[q] + _edge_cost(
                    pos[q, 0],
                    pos[q, 1],
                    nx,
                    ny,
                    length[q] / speed,
                    speed,
                    st_cen,
                    st_shp,
                    mv_cen,
                    mv_shp,
                    dt,
                    pen_w,
                    pen_s,
                )
            order = np.argsort(near_cost[:k_near])
            for k in order:
                q = near_buf[k]
                if near_cost[k] >= best_c:
                    break
                if q == near_i:
                    continue
                tq = length[q] / speed
                lq = math.hypot(nx - pos[q, 0], ny - pos[q, 1])
                if edge_free_arrays(
                    pos[q, 0],
                    pos[q, 1],
                    nx,
                    ny,
                    tq,
                    tq + lq / speed,
                    st_cen,
                    st_shp,
                    st_rad,
                    mv_cen,
                    mv_shp,
                    mv_rad,
                    dt,
                ):
                    best_p = q
                    best_c = near_cost[k]
                    break
        new = n
        pos[new, 0] = nx
        pos[new, 1] = ny
        cost[new] = best_c
        length[new] = length[best_p] + math.hypot(nx - pos[best_p, 0], ny - pos[best_p, 1])
        child_head[new] = -1
        _link(new, best_p, parent, child_head, sib_next)
        ints[I_NODES] = n + 1
        cx, cy = _cell_xy(nx, ny, lo, flt[F_CELL], ints[I_NCX], ints[I_NCY])
        c = cy * ints[I_NCX] + cx
        nxt[new] = head[c]
        head[c] = new
        changed = False
        if goal_entry(pos[best_p, 0], pos[best_p, 1], nx, ny, goal[0], goal[1], goal_radius) >= 0.0:
            goals[ints[I_GOALS]] = new
            ints[I_GOALS] += 1
            changed = True
            if ints[I_FIRST_ITER] < 0:
                ints[I_FIRST_ITER] = ints[I_ITERS]
        if rrtstar:
            t_new = length[new] / speed
            for k in range(k_near):
                q = near_buf[k]
                if q == best_p:
                    continue
                lq = math.hypot(pos[q, 0] - nx, pos[q, 1] - ny)
                c_via = best_c + _edge_cost(
                    nx,
                    ny,
                    pos[q, 0],
                    pos[q, 1],
                    t_new,
                    speed,
                    st_cen,
                    st_shp,
                    mv_cen,
                    mv_shp,
                    dt,
                    pen_w,
                    pen_s,
                )
                if c_via >= cost[q] - 1e-12:
                    continue
                if not edge_free_arrays(
                    nx,
                    ny,
                    pos[q, 0],
                    pos[q, 1],
                    t_new,
                    t_new + lq / speed,
                    st_cen,
                    st_shp,
                    st_rad,
                    mv_cen,
                    mv_shp,
                    mv_rad,
                    dt,
                ):
                    continue
                if _reparent(
                    q,
                    new,
                    c_via,
                    length[new] + lq,
                    pos,
                    parent,
                    cost,
                    length,
                    child_head,
                    sib_next,
                    stack,
                    buf_node,
                    buf_cost,
                    buf_len,
                    speed,
                    st_cen,
                    st_shp,
                    st_rad,
                    mv_cen,
                    mv_shp,
                    mv_rad,
                    dt,
                    pen_w,
                    pen_s,
                    recheck,
                ):
                    ints[I_REWIRES] += 1
                    changed = True
        if changed and ints[I_GOALS] > 0:
            _, flt[F_BEST] = best_goal_cost(
                pos, parent, cost, goals, ints[I_GOALS], goal, goal_radius, speed
            )
        if ints[I_NODES] >= 2 * ints[I_REBUILT]:
            m = ints[I_NODES]
            rn = min(gamma * math.sqrt(math.log(m) / m), eta)
            _rebuild_grid(pos, ints, flt, lo, hi, head, nxt, rn)
        if stop_on_first and not had_solution and ints[I_GOALS] > 0:
            return

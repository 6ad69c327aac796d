"""The compiled tree search behind CC-RRT* and CC-RRT (paper section 4, Algorithm 1), in space
and time.

Algorithm 1 as printed has slips: line 13 adds the edge (q_nearest, q_new) where the intended
RRT* (Karaman & Frazzoli 2011, Alg. 6) connects q_new to q_min, the cheapest feasible parent, and
line 17 is garbled; the intended rewiring removes (q_parent, q_near) and adds (q_new, q_near). This
module implements the intended RRT*: choose the cheapest collision-free parent among Near, then
rewire every near node whose cost falls through q_new, with Near of radius
min(gamma (log n / n)^(1/d), eta), d = 2.

**Space-time.** A node is a place and the time the vehicle is there (``arrive``). The edge into a
node is flown from its parent after a hover of ``leg_wait`` s at the parent, at ``leg_speed``
m/s. Extending toward a sample tries, with moving obstacles, the motions of ``OPTIONS``
(cruise, slower, or a hover first and then cruise) in order of arrival, and keeps the first that
is free: the planner decides speeds and waits, so letting traffic pass costs a wait, not a
detour flown to lose time. With static obstacles only the cruise motion is tried (waiting cannot
help). Costs (Eq. 5) are seconds: time to goal plus the clearance penalty plus ``len_w`` times
the flight time at cruise of the distance flown, so that where time must be lost, waiting or
slowing beats flying further. A rewire moves the arrival times of the whole subtree below the
rewired node; every edge of that subtree is re-checked at its new times (with its own wait and
speed), and the rewire is refused if any fails, so every edge of the tree is feasible at the
times it would be flown.

**The validity interface** (OMPL's habit): the search asks ``planner.risk``'s
``motion_free(risk, ...)`` and ``motion_penalty(risk, ...)`` about motions, and
``time_varying(risk)`` whether their times matter, and never looks inside ``risk``, the risk
model's ``RiskBundle``. The search's other arguments travel as named bundles too: ``prob``
(``Problem``: bounds, start, goal, steering, speeds), ``tree`` (``TreeArrays``: the tree,
updated in place, with its counters in ``state``, one ``STATE`` record) and ``work``
(``Work``: scratch buffers); the driver hands all four over as one boxed ``Bundles``
(``advance``).

Everything here is compiled with numba: a pure-numpy RRT* managed about 3 000 iterations per
second on this machine, well below the 30 000 target, because each iteration does dozens of tiny
array operations whose call overhead dominates. Nearest and Near use a uniform grid over the
bounds whose cell size follows the Near radius (rebuilt each time the tree doubles), so both cost
O(1) expected per query.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from planner.risk import RiskBundle, motion_free, motion_penalty, time_varying

MAX_CELLS = 1 << 18

# Motions tried when extending toward a sample with moving obstacles, in order of arrival:
# (fraction of the cruise speed, hover at the parent first in s).
OPTIONS = np.array(
    [
        [1.0, 0.0],
        [0.75, 0.0],
        [0.5, 0.0],
        [0.3, 0.0],
        [1.0, 3.0],
        [1.0, 8.0],
        [1.0, 15.0],
        [1.0, 25.0],
        [1.0, 45.0],
        [1.0, 70.0],
    ]
)


class Problem(NamedTuple):
    """The search's problem (``problem_bundle``): ENU m, s, m/s."""

    lo: np.ndarray  # (2,) lower corner of the bounds
    hi: np.ndarray  # (2,) upper corner
    start: np.ndarray  # (2,)
    goal: np.ndarray  # (2,) centre of the goal region
    goal_radius: float
    goal_bias: float  # probability of sampling in the goal region
    eta: float  # max steer step
    gamma: float  # RRT* Near constant
    speed: float  # cruise speed
    penalty_weight: float  # Eq. 5 penalty weight (0: off)
    penalty_scale_m: float
    length_weight: float  # cost: time + length_weight x distance / cruise speed
    options: np.ndarray  # (K, 2) ``OPTIONS``


# The tree's counters: one record, updated in place by the kernels.
STATE = np.dtype(
    [
        ("nodes", np.int64),
        ("goals", np.int64),  # goal nodes found (entries of ``TreeArrays.goals``)
        ("iters", np.int64),
        ("rebuilt", np.int64),  # node count at the last grid rebuild
        ("ncx", np.int64),  # grid cells along x
        ("ncy", np.int64),
        ("first_iter", np.int64),  # the iteration of the first solution (-1: none yet)
        ("rewires", np.int64),
        ("cell_m", np.float64),  # grid cell size
        ("best_cost_s", np.float64),  # cheapest cost into the goal region (inf: none)
    ]
)


class TreeArrays(NamedTuple):
    """The search tree (``tree_bundle``), updated in place: per node (capacity N) and the grid
    over the bounds that Nearest and Near search."""

    pos: np.ndarray  # (N, 2) m
    parent: np.ndarray  # (N,) -1 at the root
    cost: np.ndarray  # (N,) s
    arrive: np.ndarray  # (N,) s, planner clock
    leg_speed: np.ndarray  # (N,) m/s of the edge into the node
    leg_wait: np.ndarray  # (N,) s: hover at the parent before that edge
    child_head: np.ndarray  # (N,) first child, -1: none
    sib_next: np.ndarray  # (N,) next sibling, -1: none
    goals: np.ndarray  # (N,) the goal nodes, ``state["goals"]`` of them
    grid_head: np.ndarray  # (MAX_CELLS,) first node of each grid cell, -1: none
    grid_next: np.ndarray  # (N,) next node in the same cell
    state: np.ndarray  # (1,) ``STATE``


class Work(NamedTuple):
    """Scratch buffers of the search (``work_bundle``)."""

    near: np.ndarray  # Near's node ids
    near_cost: np.ndarray  # their lowest possible costs through the new node
    stack: np.ndarray  # a rewire's subtree walk
    node: np.ndarray  # ... its nodes,
    cost: np.ndarray  # their new costs
    time: np.ndarray  # and arrival times
    tried: np.ndarray  # (K,) motions already tried


class Bundles(NamedTuple):
    """Everything one search runs on, handed from Python ``boxed`` (``planner.boxed``) to
    ``advance``."""

    prob: Problem
    risk: RiskBundle
    tree: TreeArrays
    work: Work


def problem_bundle(
    lo: np.ndarray,
    hi: np.ndarray,
    start: np.ndarray,
    goal: np.ndarray,
    goal_radius: float,
    goal_bias: float,
    eta: float,
    gamma: float,
    speed: float,
    penalty_weight: float,
    penalty_scale_m: float,
    length_weight: float,
    options: np.ndarray,
) -> Problem:
    """The search's problem with the types the kernels are compiled for."""
    return Problem(
        lo=np.ascontiguousarray(lo, dtype=float),
        hi=np.ascontiguousarray(hi, dtype=float),
        start=np.ascontiguousarray(start, dtype=float),
        goal=np.ascontiguousarray(goal, dtype=float),
        goal_radius=float(goal_radius),
        goal_bias=float(goal_bias),
        eta=float(eta),
        gamma=float(gamma),
        speed=float(speed),
        penalty_weight=float(penalty_weight),
        penalty_scale_m=float(penalty_scale_m),
        length_weight=float(length_weight),
        options=np.ascontiguousarray(options, dtype=float),
    )


def tree_bundle(start: np.ndarray, capacity: int) -> TreeArrays:
    """An empty tree for ``capacity`` nodes with the root at ``start``."""
    pos = np.zeros((capacity, 2))
    pos[0] = start
    state = np.zeros(1, dtype=STATE)
    state["nodes"] = 1
    state["first_iter"] = -1
    state["best_cost_s"] = np.inf
    return TreeArrays(
        pos=pos,
        parent=np.full(capacity, -1, dtype=np.int64),
        cost=np.zeros(capacity),
        arrive=np.zeros(capacity),
        leg_speed=np.zeros(capacity),
        leg_wait=np.zeros(capacity),
        child_head=np.full(capacity, -1, dtype=np.int64),
        sib_next=np.full(capacity, -1, dtype=np.int64),
        goals=np.zeros(capacity, dtype=np.int64),
        grid_head=np.full(MAX_CELLS, -1, dtype=np.int64),
        grid_next=np.full(capacity, -1, dtype=np.int64),
        state=state,
    )


def work_bundle(capacity: int) -> Work:
    """Scratch buffers of the search for a tree of ``capacity`` nodes."""
    return Work(
        near=np.zeros(4096, dtype=np.int64),
        near_cost=np.zeros(4096),
        stack=np.zeros(capacity, dtype=np.int64),
        node=np.zeros(capacity, dtype=np.int64),
        cost=np.zeros(capacity),
        time=np.zeros(capacity),
        tried=np.zeros(OPTIONS.shape[0], dtype=np.bool_),
    )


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
def rebuild_grid(tree, lo, hi, hc):
    """Re-bucket every node into a grid of cell size >= ``hc`` (m) over the bounds."""
    pos, head, nxt, st = tree.pos, tree.grid_head, tree.grid_next, tree.state[0]
    w = hi[0] - lo[0]
    h = hi[1] - lo[1]
    hc = max(hc, math.sqrt(w * h / MAX_CELLS) * 1.001)
    ncx = max(1, int(math.ceil(w / hc)))
    ncy = max(1, int(math.ceil(h / hc)))
    head[: ncx * ncy] = -1
    for i in range(st.nodes):
        cx, cy = _cell_xy(pos[i, 0], pos[i, 1], lo, hc, ncx, ncy)
        c = cy * ncx + cx
        nxt[i] = head[c]
        head[c] = i
    st.ncx = ncx
    st.ncy = ncy
    st.rebuilt = st.nodes
    st.cell_m = hc


@njit(cache=True, nogil=True)
def _nearest(x, y, tree, lo):
    pos, head, nxt, st = tree.pos, tree.grid_head, tree.grid_next, tree.state[0]
    hc = st.cell_m
    ncx = st.ncx
    ncy = st.ncy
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
def _near(x, y, rad, tree, lo, out):
    pos, head, nxt, st = tree.pos, tree.grid_head, tree.grid_next, tree.state[0]
    hc = st.cell_m
    ncx = st.ncx
    ncy = st.ncy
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
def _motion(risk, prob, ax, ay, ta, bx, by, wait, leg_speed):
    """The edge a -> b: hover ``wait`` s at a from ``ta``, then fly at ``leg_speed``.
    Returns (free, arrival time at b, edge cost in s)."""
    length = math.hypot(bx - ax, by - ay)
    td = ta + wait
    tb = td + length / leg_speed
    if wait > 0.0 and not motion_free(risk, ax, ay, ax, ay, ta, td):
        return False, tb, np.inf
    if not motion_free(risk, ax, ay, bx, by, td, tb):
        return False, tb, np.inf
    pen_w = prob.penalty_weight
    cost = tb - ta + prob.length_weight * length / prob.speed
    if pen_w > 0.0:
        pen_s = prob.penalty_scale_m
        if wait > 0.0:
            cost += motion_penalty(risk, ax, ay, ax, ay, ta, td, pen_w, pen_s)
        cost += motion_penalty(risk, ax, ay, bx, by, td, tb, pen_w, pen_s)
    return True, tb, cost


@njit(cache=True, nogil=True)
def _motion_lower_cost(prob, ax, ay, bx, by):
    """The cheapest an edge a -> b can cost: at cruise, no hover, no penalty (s)."""
    length = math.hypot(bx - ax, by - ay)
    return (1.0 + prob.length_weight) * length / prob.speed


@njit(cache=True, nogil=True)
def _first_free_option(risk, prob, ax, ay, ta, bx, by, n_options, tried):
    """The motion a -> b among the first ``n_options`` of ``OPTIONS`` that arrives first and is
    free: (index or -1, arrival, cost). ``tried`` is scratch (bool per option)."""
    opts = prob.options
    speed = prob.speed
    length = math.hypot(bx - ax, by - ay)
    tried[:n_options] = False
    for _ in range(n_options):
        k = -1
        t_k = np.inf
        for j in range(n_options):
            if not tried[j]:
                t_j = opts[j, 1] + length / (speed * opts[j, 0])
                if t_j < t_k:
                    t_k = t_j
                    k = j
        tried[k] = True
        free, tb, cost = _motion(risk, prob, ax, ay, ta, bx, by, opts[k, 1], speed * opts[k, 0])
        if free:
            return k, tb, cost
    return -1, np.inf, np.inf


@njit(cache=True, nogil=True)
def _link(child, parent_id, tree):
    parent, child_head, sib_next = tree.parent, tree.child_head, tree.sib_next
    parent[child] = parent_id
    sib_next[child] = child_head[parent_id]
    child_head[parent_id] = child


@njit(cache=True, nogil=True)
def _unlink(child, tree):
    parent, child_head, sib_next = tree.parent, tree.child_head, tree.sib_next
    p = parent[child]
    if child_head[p] == child:
        child_head[p] = sib_next[child]
        return
    i = child_head[p]
    while sib_next[i] != child:
        i = sib_next[i]
    sib_next[i] = sib_next[child]


@njit(cache=True, nogil=True)
def best_goal_cost(tree, goal, goal_radius):
    """(node, cost to the goal region) of the cheapest goal node, cut where its edge enters."""
    pos, parent, cost, goals = tree.pos, tree.parent, tree.cost, tree.goals
    best = -1
    best_c = np.inf
    for k in range(tree.state[0].goals):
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
def _reparent(node, new_parent, new_cost, new_arrive, risk, prob, tree, work, recheck):
    """Move ``node`` under ``new_parent`` (edge at cruise, no hover); with ``recheck`` the
    subtree's edges are re-checked at their new times, each with its own hover and speed."""
    pos, cost, arrive = tree.pos, tree.cost, tree.arrive
    leg_speed, leg_wait = tree.leg_speed, tree.leg_wait
    child_head, sib_next = tree.child_head, tree.sib_next
    stack, buf_node, buf_cost, buf_time = work.stack, work.node, work.cost, work.time
    d_cost = new_cost - cost[node]
    d_time = new_arrive - arrive[node]
    buf_node[0] = node
    buf_cost[0] = new_cost
    buf_time[0] = new_arrive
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
                free, tc, ec = _motion(
                    risk, prob, pos[u, 0], pos[u, 1], buf_time[k], pos[c, 0], pos[c, 1],
                    leg_wait[c], leg_speed[c],
                )  # fmt: skip
                if not free:
                    return False
                buf_cost[m] = buf_cost[k] + ec
                buf_time[m] = tc
            else:
                buf_cost[m] = cost[c] + d_cost
                buf_time[m] = arrive[c] + d_time
            buf_node[m] = c
            stack[top] = m
            top += 1
            m += 1
            c = sib_next[c]
    _unlink(node, tree)
    _link(node, new_parent, tree)
    leg_speed[node] = prob.speed
    leg_wait[node] = 0.0
    for k in range(m):
        cost[buf_node[k]] = buf_cost[k]
        arrive[buf_node[k]] = buf_time[k]
    return True


@njit(cache=True, nogil=True)
def _sample(prob, informed, c_best_len, out):
    lo, hi, start, goal = prob.lo, prob.hi, prob.start, prob.goal
    goal_radius = prob.goal_radius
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
    if np.random.random() < prob.goal_bias:
        rr = goal_radius * math.sqrt(np.random.random())
        th = 2.0 * math.pi * np.random.random()
        out[0] = goal[0] + rr * math.cos(th)
        out[1] = goal[1] + rr * math.sin(th)
        return
    out[0] = lo[0] + (hi[0] - lo[0]) * np.random.random()
    out[1] = lo[1] + (hi[1] - lo[1]) * np.random.random()


@njit(cache=True, nogil=True)
def _near_gamma(prob, informed, c_best_len):
    """gamma scaled to the measure of the set still sampled: the informed ellipse once a solution
    exists (as in Informed RRT*, Gammell et al. 2014), since mu(X_free) enters gamma as its root."""
    gamma = prob.gamma
    if not informed or c_best_len == np.inf:
        return gamma
    lo, hi, start, goal = prob.lo, prob.hi, prob.start, prob.goal
    c_max = c_best_len + prob.goal_radius
    c_min = math.hypot(goal[0] - start[0], goal[1] - start[1])
    area_ell = 0.25 * math.pi * c_max * math.sqrt(max(c_max * c_max - c_min * c_min, 0.0))
    area_box = (hi[0] - lo[0]) * (hi[1] - lo[1])
    return gamma * math.sqrt(min(area_ell, area_box) / area_box)


@njit(cache=True, nogil=True)
def advance(search, n_iter, stop_on_first, rrtstar, informed):
    """``run_iterations`` on a boxed ``Bundles`` (``search``): the driver's call per chunk."""
    b = search.value
    run_iterations(n_iter, stop_on_first, rrtstar, informed, b.prob, b.risk, b.tree, b.work)


@njit(cache=True, nogil=True)
def run_iterations(n_iter, stop_on_first, rrtstar, informed, prob, risk, tree, work):
    """Grow the tree by up to ``n_iter`` iterations; return early on the first solution if asked.

    ``tree`` is updated in place, so successive calls continue the same search (the driver calls
    this in chunks to honour its budget, through ``advance``). Whether the risk model's answers
    depend on time (``time_varying``) decides what is tried: if not, only the cruise motion, and
    rewires keep
    subtrees as they are.
    """
    pos, cost, arrive = tree.pos, tree.cost, tree.arrive
    leg_speed, leg_wait, child_head = tree.leg_speed, tree.leg_wait, tree.child_head
    goals, head, nxt, st = tree.goals, tree.grid_head, tree.grid_next, tree.state[0]
    near_buf, near_cost, tried = work.near, work.near_cost, work.tried
    lo, hi, goal, goal_radius = prob.lo, prob.hi, prob.goal, prob.goal_radius
    eta, speed, options = prob.eta, prob.speed, prob.options
    # The informed ellipse bounds path length: cost >= (1 + len_w) length / speed.
    to_len = speed / (1.0 + prob.length_weight)
    sample = np.empty(2)
    cap = pos.shape[0]
    recheck = time_varying(risk)
    n_options = options.shape[0] if recheck else 1
    had_solution = st.goals > 0
    for _ in range(n_iter):
        n = st.nodes
        if n >= cap:
            return
        st.iters += 1
        _sample(prob, informed, st.best_cost_s * to_len, sample)
        near_i = _nearest(sample[0], sample[1], tree, lo)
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
        opt, best_t, best_ec = _first_free_option(
            risk, prob, pos[near_i, 0], pos[near_i, 1], arrive[near_i], nx, ny, n_options, tried
        )
        if opt < 0:
            continue
        best_p = near_i
        best_opt = opt
        best_c = cost[near_i] + best_ec
        k_near = 0
        if rrtstar:
            rn = min(
                _near_gamma(prob, informed, st.best_cost_s * to_len)
                * math.sqrt(math.log(n + 1) / (n + 1)),
                eta,
            )
            k_near = _near(nx, ny, rn, tree, lo, near_buf)
            for k in range(k_near):
                q = near_buf[k]
                near_cost[k] = cost[q] + _motion_lower_cost(prob, pos[q, 0], pos[q, 1], nx, ny)
            # Branch and bound: candidates by their lowest possible cost, each checked with the
            # motions in order of arrival, until no candidate can beat the best found.
            order = np.argsort(near_cost[:k_near])
            for k in order:
                q = near_buf[k]
                if near_cost[k] >= best_c:
                    break
                if q == near_i:
                    continue
                opt, t_q, ec = _first_free_option(
                    risk, prob, pos[q, 0], pos[q, 1], arrive[q], nx, ny, n_options, tried
                )
                if opt >= 0 and cost[q] + ec < best_c:
                    best_p, best_opt, best_t, best_c = q, opt, t_q, cost[q] + ec
        new = n
        pos[new, 0] = nx
        pos[new, 1] = ny
        cost[new] = best_c
        arrive[new] = best_t
        leg_speed[new] = speed * options[best_opt, 0]
        leg_wait[new] = options[best_opt, 1]
        child_head[new] = -1
        _link(new, best_p, tree)
        st.nodes = n + 1
        cx, cy = _cell_xy(nx, ny, lo, st.cell_m, st.ncx, st.ncy)
        c = cy * st.ncx + cx
        nxt[new] = head[c]
        head[c] = new
        changed = False
        if goal_entry(pos[best_p, 0], pos[best_p, 1], nx, ny, goal[0], goal[1], goal_radius) >= 0.0:
            goals[st.goals] = new
            st.goals += 1
            changed = True
            if st.first_iter < 0:
                st.first_iter = st.iters
        if rrtstar:
            for k in range(k_near):
                q = near_buf[k]
                if q == best_p:
                    continue
                if cost[new] + _motion_lower_cost(prob, nx, ny, pos[q, 0], pos[q, 1]) >= (
                    cost[q] - 1e-12
                ):
                    continue
                free, t_q, ec = _motion(
                    risk, prob, nx, ny, arrive[new], pos[q, 0], pos[q, 1], 0.0, speed
                )
                c_via = cost[new] + ec
                if not free or c_via >= cost[q] - 1e-12:
                    continue
                if _reparent(q, new, c_via, t_q, risk, prob, tree, work, recheck):
                    st.rewires += 1
                    changed = True
        if changed and st.goals > 0:
            _, st.best_cost_s = best_goal_cost(tree, goal, goal_radius)
        if st.nodes >= 2 * st.rebuilt:
            m = st.nodes
            rn = min(prob.gamma * math.sqrt(math.log(m) / m), eta)
            rebuild_grid(tree, lo, hi, rn)
        if stop_on_first and not had_solution and st.goals > 0:
            return

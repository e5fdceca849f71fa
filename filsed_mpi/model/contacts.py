"""Contact between beads (docs/model.md §2): the model has no excluded volume of its own.

Two beads overlap when their centres come closer than ``2a`` and they are not bonded neighbours
(beads ``i`` and ``i+1`` of one filament sit at exactly ``b = 2a``). The solver checks this
after every step, so an overlap is always detected and reported, never silent. By default the
first contact ends the run (``collide``); with ``contact = "repel"`` a short-ranged steric
repulsion (``steric_force``, a harmonic soft core, zero beyond ``2a``) keeps beads apart and
the run goes on.
"""
import numpy as np
from numba import njit


@njit(cache=True)
def closest_nonbonded_pair(positions, n_fil, N):
    """``(distance, i, j)`` of the closest pair of beads that are not bonded neighbours.

    Counts pairs on one filament with ``|i - j| >= 2`` and all pairs on different filaments.
    Returns ``(inf, -1, -1)`` when there is no such pair.
    """
    n = n_fil * N
    best = np.inf
    best_i = -1
    best_j = -1
    for i in range(n):
        fi = i // N
        for j in range(i + 1, n):
            if j == i + 1 and j // N == fi:
                continue
            dx = positions[i, 0] - positions[j, 0]
            dy = positions[i, 1] - positions[j, 1]
            dz = positions[i, 2] - positions[j, 2]
            d2 = dx * dx + dy * dy + dz * dz
            if d2 < best:
                best = d2
                best_i = i
                best_j = j
    return np.sqrt(best), best_i, best_j


@njit(cache=True)
def closest_interfilament_distance(positions, N):
    """Smallest centre-to-centre distance between a bead of filament 1 and one of filament 2."""
    best = np.inf
    for i in range(N):
        for j in range(N, 2 * N):
            dx = positions[i, 0] - positions[j, 0]
            dy = positions[i, 1] - positions[j, 1]
            dz = positions[i, 2] - positions[j, 2]
            d2 = dx * dx + dy * dy + dz * dz
            if d2 < best:
                best = d2
    return np.sqrt(best)


@njit(cache=True, inline="always")
def steric_magnitude(x, stiffness, ramp):
    """The repulsion's force ``F(x)`` at an overlap ``x = 2a - r > 0``: ``k x`` with a hard
    onset (``ramp = 0``); with an onset ramp of depth ``ramp`` (length), ``k x^2 / (2 ramp)``
    below it and ``k (x - ramp/2)`` beyond: the stiffness ``F'`` grows from 0 at contact to
    ``k`` at ``x = ramp``, so the force is C^1 in the distance (``steric_slope``)."""
    if x < ramp:
        return stiffness * x * x / (2.0 * ramp)
    return stiffness * (x - 0.5 * ramp)


@njit(cache=True, inline="always")
def steric_slope(x, stiffness, ramp):
    """``F'(x)``, the radial stiffness of a pair at overlap ``x`` (``steric_magnitude``)."""
    if x < ramp:
        return stiffness * x / ramp
    return stiffness


@njit(cache=True)
def steric_energy(positions, n_fil, N, a, stiffness, ramp=0.0):
    """Soft-core repulsion between non-bonded beads, ``U(x)`` of the overlap ``x = 2a - r``:
    ``(k/2) x^2`` for ``r < 2a`` with a hard onset (``ramp = 0``); with an onset ramp of depth
    ``ramp``, ``k x^3 / (6 ramp)`` below it and ``k (x^2/2 - ramp x/2 + ramp^2/6)`` beyond
    (``steric_magnitude`` is ``U'``).

    Zero, with zero force, from contact on (so nothing changes while beads stay apart); the
    force grows linearly with the overlap. Harmonic rather than Lennard-Jones because its
    stiffness ``k`` is bounded, which keeps the explicitly treated repulsion from dictating
    tiny steps.
    """
    n = n_fil * N
    contact = 2.0 * a
    energy = 0.0
    for i in range(n):
        fi = i // N
        for j in range(i + 1, n):
            if j == i + 1 and j // N == fi:
                continue
            dx = positions[i, 0] - positions[j, 0]
            dy = positions[i, 1] - positions[j, 1]
            dz = positions[i, 2] - positions[j, 2]
            r = np.sqrt(dx * dx + dy * dy + dz * dz)
            if r < contact:
                x = contact - r
                if x < ramp:
                    energy += stiffness * x ** 3 / (6.0 * ramp)
                elif ramp > 0.0:
                    energy += stiffness * (0.5 * x * x - 0.5 * ramp * x + ramp * ramp / 6.0)
                else:
                    energy += 0.5 * stiffness * x ** 2
    return energy


@njit(cache=True)
def steric_force(positions, n_fil, N, a, stiffness, out, ramp=0.0):
    """Add ``-grad steric_energy`` to ``out`` ``(n, 3)``; returns ``out``."""
    n = n_fil * N
    contact = 2.0 * a
    for i in range(n):
        fi = i // N
        for j in range(i + 1, n):
            if j == i + 1 and j // N == fi:
                continue
            dx = positions[i, 0] - positions[j, 0]
            dy = positions[i, 1] - positions[j, 1]
            dz = positions[i, 2] - positions[j, 2]
            r = np.sqrt(dx * dx + dy * dy + dz * dz)
            if r < contact:
                scale = steric_magnitude(contact - r, stiffness, ramp) / r
                out[i, 0] += scale * dx
                out[i, 1] += scale * dy
                out[i, 2] += scale * dz
                out[j, 0] -= scale * dx
                out[j, 1] -= scale * dy
                out[j, 2] -= scale * dz
    return out


# --------------------------------------------------------------------------------------------
# Cell lists: the same pairs in O(n log n) for many beads (clouds of filaments)

#: Above this many beads the contact kernels use the cell list (``closest_pair``,
#: ``add_steric_force``); at or below it the all-pairs kernels above, whose summation order
#: every existing result was computed in (the paper scenes have at most 2 x 1000 beads).
CELL_LIST_MIN_BEADS = 2001


@njit(cache=True)
def _cells(positions, cell):
    """``(index, sorted_keys, order, dims)``: each bead's integer cell ``(n, 3)``, the beads'
    linear cell keys sorted and the bead order that sorts them, and the grid's extent."""
    n = positions.shape[0]
    lo = np.empty(3)
    hi = np.empty(3)
    for c in range(3):
        lo[c] = positions[0, c]
        hi[c] = positions[0, c]
    for i in range(n):
        for c in range(3):
            lo[c] = min(lo[c], positions[i, c])
            hi[c] = max(hi[c], positions[i, c])
    dims = np.empty(3, dtype=np.int64)
    for c in range(3):
        dims[c] = int(np.floor((hi[c] - lo[c]) / cell)) + 1
    index = np.empty((n, 3), dtype=np.int64)
    keys = np.empty(n, dtype=np.int64)
    for i in range(n):
        for c in range(3):
            k = int(np.floor((positions[i, c] - lo[c]) / cell))
            index[i, c] = min(max(k, 0), dims[c] - 1)
        keys[i] = (index[i, 0] * dims[1] + index[i, 1]) * dims[2] + index[i, 2]
    order = np.argsort(keys, kind="mergesort")
    return index, keys[order], order, dims


@njit(cache=True)
def _neighbour_pairs(positions, n_fil, N, cutoff, interfilament_only, skip_bonded=True):
    """Every pair ``i < j`` closer than ``cutoff`` that is not bonded (unless ``skip_bonded``
    is False; and, with ``interfilament_only``, not on one filament): ``(i, j, r)`` arrays, by
    a cell list of cell size ``cutoff`` (pairs closer than it lie in adjacent cells)."""
    n = n_fil * N
    index, sorted_keys, order, dims = _cells(positions, cutoff)
    capacity = 16 + 4 * n
    first = np.empty(capacity, dtype=np.int64)
    second = np.empty(capacity, dtype=np.int64)
    distance = np.empty(capacity)
    count = 0
    cut2 = cutoff * cutoff
    for i in range(n):
        fi = i // N
        for ox in range(-1, 2):
            cx = index[i, 0] + ox
            if cx < 0 or cx >= dims[0]:
                continue
            for oy in range(-1, 2):
                cy = index[i, 1] + oy
                if cy < 0 or cy >= dims[1]:
                    continue
                for oz in range(-1, 2):
                    cz = index[i, 2] + oz
                    if cz < 0 or cz >= dims[2]:
                        continue
                    key = (cx * dims[1] + cy) * dims[2] + cz
                    p = np.searchsorted(sorted_keys, key)
                    while p < n and sorted_keys[p] == key:
                        j = order[p]
                        p += 1
                        if j <= i:
                            continue
                        if j // N == fi and (interfilament_only
                                             or (skip_bonded and j == i + 1)):
                            continue
                        dx = positions[i, 0] - positions[j, 0]
                        dy = positions[i, 1] - positions[j, 1]
                        dz = positions[i, 2] - positions[j, 2]
                        d2 = dx * dx + dy * dy + dz * dz
                        if d2 < cut2:
                            if count == capacity:
                                capacity *= 2
                                first = _grow_int(first, capacity)
                                second = _grow_int(second, capacity)
                                distance = _grow_float(distance, capacity)
                            first[count] = i
                            second[count] = j
                            distance[count] = np.sqrt(d2)
                            count += 1
    return first[:count], second[:count], distance[:count]


@njit(cache=True)
def _grow_int(values, capacity):
    out = np.empty(capacity, dtype=np.int64)
    out[:values.shape[0]] = values
    return out


@njit(cache=True)
def _grow_float(values, capacity):
    out = np.empty(capacity)
    out[:values.shape[0]] = values
    return out


@njit(cache=True)
def closest_pair_cells(positions, n_fil, N, cutoff, interfilament_only):
    """``(distance, i, j)`` of the closest non-bonded pair (with ``interfilament_only``: of
    beads on different filaments) *among those closer than* ``cutoff``; ``(inf, -1, -1)`` when
    no pair is that close. Cell list, ``O(n log n)``."""
    first, second, distance = _neighbour_pairs(positions, n_fil, N, cutoff,
                                               interfilament_only)
    if distance.shape[0] == 0:
        return np.inf, -1, -1
    k = np.argmin(distance)
    return distance[k], first[k], second[k]


@njit(cache=True)
def steric_force_cells(positions, n_fil, N, a, stiffness, out, ramp=0.0):
    """``steric_force`` by a cell list (the same pairs, summed in another order)."""
    first, second, distance = _neighbour_pairs(positions, n_fil, N, 2.0 * a, False)
    contact = 2.0 * a
    for k in range(first.shape[0]):
        i = first[k]
        j = second[k]
        r = distance[k]
        dx = positions[i, 0] - positions[j, 0]
        dy = positions[i, 1] - positions[j, 1]
        dz = positions[i, 2] - positions[j, 2]
        scale = steric_magnitude(contact - r, stiffness, ramp) / r
        out[i, 0] += scale * dx
        out[i, 1] += scale * dy
        out[i, 2] += scale * dz
        out[j, 0] -= scale * dx
        out[j, 1] -= scale * dy
        out[j, 2] -= scale * dz
    return out


@njit(cache=True)
def closest_interfilament_pair(positions, n_fil, N):
    """``(distance, i, j)`` of the closest beads of different filaments, all pairs
    (any number of filaments; ``(inf, -1, -1)`` for one filament)."""
    n = n_fil * N
    best = np.inf
    best_i = -1
    best_j = -1
    for i in range(n):
        for j in range((i // N + 1) * N, n):
            dx = positions[i, 0] - positions[j, 0]
            dy = positions[i, 1] - positions[j, 1]
            dz = positions[i, 2] - positions[j, 2]
            d2 = dx * dx + dy * dy + dz * dz
            if d2 < best:
                best = d2
                best_i = i
                best_j = j
    return np.sqrt(best), best_i, best_j


@njit(cache=True)
def near_pairs(positions, cutoff):
    """Every pair ``(i, j)``, ``i < j``, of beads closer than ``cutoff`` (``r < cutoff``),
    bonded or not, as an ``(m, 2)`` int64 array sorted by ``i`` then ``j``: the cell list above
    (``model.summation`` corrects RPY's overlapping pairs with it)."""
    n = positions.shape[0]
    if n < 2:
        return np.empty((0, 2), dtype=np.int64)
    first, second, _ = _neighbour_pairs(positions, 1, n, cutoff, False, False)
    pairs = np.empty((first.shape[0], 2), dtype=np.int64)
    sort = np.argsort(first * n + second)
    for k in range(first.shape[0]):
        pairs[k, 0] = first[sort[k]]
        pairs[k, 1] = second[sort[k]]
    return pairs


# --------------------------------------------------------------------------------------------
# A periodic box: the same pairs under the minimum image (the state keeps unwrapped positions;
# the search wraps them into the box ``box = (Lx, Ly, Lz)``)

@njit(cache=True)
def _periodic_pairs(positions, n_fil, N, cutoff, interfilament_only, skip_bonded, box):
    """``(i, j, r, delta)`` of every pair ``i < j`` whose minimum image is closer than
    ``cutoff`` (not bonded unless ``skip_bonded`` is False; with ``interfilament_only`` not on
    one filament); ``delta (m, 3)`` is the minimum image of ``r_i - r_j``. A cell list on the
    box (cells of at least ``cutoff``, wrapped), or all pairs where a box edge holds fewer than
    three cells. Needs ``cutoff < min(box) / 2`` (one image at most is that close)."""
    n = n_fil * N
    wrapped = np.empty((n, 3))
    nc = np.empty(3, dtype=np.int64)
    for c in range(3):
        nc[c] = max(1, int(np.floor(box[c] / cutoff)))
    for i in range(n):
        for c in range(3):
            w = positions[i, c] / box[c]
            wrapped[i, c] = (w - np.floor(w)) * box[c]
    cell = np.empty((n, 3), dtype=np.int64)
    keys = np.empty(n, dtype=np.int64)
    for i in range(n):
        for c in range(3):
            cell[i, c] = min(int(wrapped[i, c] / box[c] * nc[c]), nc[c] - 1)
        keys[i] = (cell[i, 0] * nc[1] + cell[i, 1]) * nc[2] + cell[i, 2]
    order = np.argsort(keys, kind="mergesort")
    sorted_keys = keys[order]
    all_pairs = nc[0] < 3 or nc[1] < 3 or nc[2] < 3
    capacity = 16 + 4 * n
    first = np.empty(capacity, dtype=np.int64)
    second = np.empty(capacity, dtype=np.int64)
    distance = np.empty(capacity)
    delta = np.empty((capacity, 3))
    count = 0
    cut2 = cutoff * cutoff
    d = np.empty(3)
    candidates = np.empty(n, dtype=np.int64)
    for i in range(n):
        fi = i // N
        m = 0
        if all_pairs:
            for j in range(i + 1, n):
                candidates[m] = j
                m += 1
        else:
            for o in range(27):
                cx = (cell[i, 0] + o // 9 - 1) % nc[0]
                cy = (cell[i, 1] + (o // 3) % 3 - 1) % nc[1]
                cz = (cell[i, 2] + o % 3 - 1) % nc[2]
                key = (cx * nc[1] + cy) * nc[2] + cz
                p = np.searchsorted(sorted_keys, key)
                while p < n and sorted_keys[p] == key:
                    if order[p] > i:
                        candidates[m] = order[p]
                        m += 1
                    p += 1
        for q in range(m):
            j = candidates[q]
            if j // N == fi and (interfilament_only or (skip_bonded and j == i + 1)):
                continue
            d2 = 0.0
            for c in range(3):
                x = positions[i, c] - positions[j, c]
                x -= box[c] * np.rint(x / box[c])
                d[c] = x
                d2 += x * x
            if d2 < cut2:
                if count == capacity:
                    capacity *= 2
                    first = _grow_int(first, capacity)
                    second = _grow_int(second, capacity)
                    distance = _grow_float(distance, capacity)
                    grown = np.empty((capacity, 3))
                    grown[:count] = delta[:count]
                    delta = grown
                first[count] = i
                second[count] = j
                distance[count] = np.sqrt(d2)
                for c in range(3):
                    delta[count, c] = d[c]
                count += 1
    return first[:count], second[:count], distance[:count], delta[:count]


@njit(cache=True)
def steric_force_periodic(positions, n_fil, N, a, stiffness, box, out, ramp=0.0):
    """``steric_force`` under the minimum image in ``box``."""
    first, second, distance, delta = _periodic_pairs(positions, n_fil, N, 2.0 * a, False,
                                                     True, box)
    contact = 2.0 * a
    for k in range(first.shape[0]):
        scale = steric_magnitude(contact - distance[k], stiffness, ramp) / distance[k]
        for c in range(3):
            out[first[k], c] += scale * delta[k, c]
            out[second[k], c] -= scale * delta[k, c]
    return out


def _box_array(box) -> np.ndarray:
    return np.ascontiguousarray(box, dtype=float).reshape(3)


def closest_pair(positions, n_fil, N, cutoff, interfilament_only=False, box=None):
    """``(distance, i, j)`` of the closest non-bonded (or inter-filament) pair, exact when it
    is closer than ``cutoff``: all pairs up to ``CELL_LIST_MIN_BEADS`` beads (the exact global
    minimum, as before), a cell list of cell size ``cutoff`` beyond (``(inf, -1, -1)`` when no
    pair is closer than ``cutoff``). In a periodic ``box``: the minimum image, the pairs
    closer than ``cutoff`` only (``_periodic_pairs``)."""
    if box is not None:
        first, second, distance, _ = _periodic_pairs(positions, n_fil, N, float(cutoff),
                                                     bool(interfilament_only), True,
                                                     _box_array(box))
        if distance.shape[0] == 0:
            return np.inf, -1, -1
        k = int(np.argmin(distance))
        return float(distance[k]), int(first[k]), int(second[k])
    if n_fil * N <= CELL_LIST_MIN_BEADS:
        if interfilament_only:
            return closest_interfilament_pair(positions, n_fil, N)
        return closest_nonbonded_pair(positions, n_fil, N)
    return closest_pair_cells(positions, n_fil, N, float(cutoff), bool(interfilament_only))


def add_steric_force(positions, n_fil, N, a, stiffness, out, box=None, ramp=0.0):
    """``steric_force`` (all pairs, today's summation order) up to ``CELL_LIST_MIN_BEADS``
    beads, ``steric_force_cells`` beyond; ``steric_force_periodic`` in a periodic ``box``.
    ``ramp``: the onset ramp's depth (``steric_magnitude``; 0, a hard onset)."""
    ramp = float(ramp)
    if box is not None:
        return steric_force_periodic(positions, n_fil, N, a, stiffness, _box_array(box), out,
                                     ramp)
    if n_fil * N <= CELL_LIST_MIN_BEADS:
        return steric_force(positions, n_fil, N, a, stiffness, out, ramp)
    return steric_force_cells(positions, n_fil, N, a, stiffness, out, ramp)


# --------------------------------------------------------------------------------------------
# The repulsion inside an implicit step: its radial stiffness between beads in contact

def steric_contacts(positions, n_fil, N, a, box=None, stiffness=1.0, ramp=0.0):
    """``(first, second, normals, stiffnesses)``: the non-bonded pairs in contact (``r < 2a``;
    in a periodic ``box`` under the minimum image), the unit normals ``(r_i - r_j) / r`` of
    those (minimum) images ``(m, 3)`` and each pair's radial stiffness ``F'`` ``(m,)``
    (``steric_slope``: ``stiffness`` itself with a hard onset), where ``steric_force`` acts."""
    if box is None:
        first, second, distance = _neighbour_pairs(positions, n_fil, N, 2.0 * a, False)
        normals = _normals(positions, first, second, distance)
    else:
        first, second, distance, delta = _periodic_pairs(positions, n_fil, N, 2.0 * a, False,
                                                         True, _box_array(box))
        normals = delta / distance[:, None]
    return first, second, normals, _slopes(distance, 2.0 * a, float(stiffness), float(ramp))


@njit(cache=True)
def _normals(positions, first, second, distance):
    normals = np.empty((first.shape[0], 3))
    for k in range(first.shape[0]):
        for c in range(3):
            normals[k, c] = (positions[first[k], c] - positions[second[k], c]) / distance[k]
    return normals


@njit(cache=True)
def _slopes(distance, contact, stiffness, ramp):
    out = np.empty(distance.shape[0])
    for k in range(distance.shape[0]):
        out[k] = steric_slope(contact - distance[k], stiffness, ramp)
    return out


@njit(cache=True)
def contact_stiffness_times(first, second, normals, stiffness, u):
    """``C u`` for ``u`` flattened ``(3n,)``: ``C = sum_pairs k_p (n n^T) (e_i - e_j)(e_i - e_j)^T``,
    the radial part of the Hessian of ``steric_energy`` at the pairs in contact; ``stiffness``
    holds each pair's ``k_p`` ``(m,)`` (``steric_contacts``).

    The full Hessian adds ``-F(x) / r (I - n n^T)`` per pair, a softening across the normal
    that is not stiff; ``C`` is positive semi-definite and carries all the stiffness (``k_p``
    along the line of centres), which is what an implicit step must take implicitly.
    """
    out = np.zeros(u.shape[0])
    for p in range(first.shape[0]):
        i = 3 * first[p]
        j = 3 * second[p]
        s = 0.0
        for c in range(3):
            s += normals[p, c] * (u[i + c] - u[j + c])
        s *= stiffness[p]
        for c in range(3):
            out[i + c] += s * normals[p, c]
            out[j + c] -= s * normals[p, c]
    return out


@njit(cache=True)
def contact_stiffness_entries(first, second, normals, stiffness):
    """``C`` of ``contact_stiffness_times`` as coordinate entries ``(rows, cols, values)``
    (36 a pair, duplicates to be summed): the one assembly of ``C`` that the dense matrix and
    the sparse error filter of the implicit step both take."""
    m = first.shape[0]
    rows = np.empty(36 * m, dtype=np.int64)
    cols = np.empty(36 * m, dtype=np.int64)
    values = np.empty(36 * m)
    k = 0
    # the (i, i) blocks of every pair, then (j, j), (i, j), (j, i): the order the sums go in
    for placement in range(4):
        sign = 1.0 if placement < 2 else -1.0
        for p in range(m):
            i = 3 * (first[p] if placement in (0, 2) else second[p])
            j = 3 * (first[p] if placement in (0, 3) else second[p])
            for c in range(3):
                for d in range(3):
                    rows[k] = i + c
                    cols[k] = j + d
                    values[k] = sign * stiffness[p] * normals[p, c] * normals[p, d]
                    k += 1
    return rows, cols, values


@njit(cache=True)
def contact_stiffness_matrix(first, second, normals, stiffness, n):
    """``C`` of ``contact_stiffness_times`` as a dense ``(3n, 3n)`` matrix (the dense solver)."""
    rows, cols, values = contact_stiffness_entries(first, second, normals, stiffness)
    C = np.zeros((3 * n, 3 * n))
    for k in range(rows.shape[0]):
        C[rows[k], cols[k]] += values[k]
    return C


@njit(cache=True)
def contact_filament_blocks(first, second, normals, stiffness, n_fil, N):
    """``C`` seen by each filament alone, for the Krylov preconditioner: ``(filaments, blocks)``,
    the filaments touching anything and their ``(3N, 3N)`` blocks. A pair on one filament enters
    whole; a pair of two filaments gives each bead ``k_p n n^T`` (its partner held fixed)."""
    touched = np.zeros(n_fil, dtype=np.int64)
    for p in range(first.shape[0]):
        touched[first[p] // N] = 1
        touched[second[p] // N] = 1
    filaments = np.nonzero(touched)[0]
    slot = -np.ones(n_fil, dtype=np.int64)
    for s in range(filaments.shape[0]):
        slot[filaments[s]] = s
    blocks = np.zeros((filaments.shape[0], 3 * N, 3 * N))
    for p in range(first.shape[0]):
        fi = first[p] // N
        fj = second[p] // N
        i = 3 * (first[p] - fi * N)
        j = 3 * (second[p] - fj * N)
        for c in range(3):
            for d in range(3):
                value = stiffness[p] * normals[p, c] * normals[p, d]
                blocks[slot[fi], i + c, i + d] += value
                blocks[slot[fj], j + c, j + d] += value
                if fi == fj:
                    blocks[slot[fi], i + c, j + d] -= value
                    blocks[slot[fi], j + c, i + d] -= value
    return filaments, blocks

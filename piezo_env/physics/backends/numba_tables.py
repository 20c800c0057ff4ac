"""The tables' leg maps packed for the numba kernel: the modal map's weights where W has
the reduced leg's modal structure, else the general sparse schedule (:data:`MAP_LANES`
independent sums at a time), and the packing of float and int arrays into one argument.
Pure numpy, run once per :class:`~piezo_env.physics.kernel.MotorTables`.
"""

from __future__ import annotations

import numpy as np

from .numba_ir import MAP_LANES, MODAL_WEIGHTS


def _lane_blocks(Wg: np.ndarray) -> list[list[tuple[int, np.ndarray]]]:
    """One rate's map W (n_in, ny) as blocks of :data:`MAP_LANES` lanes (column, rows).

    Each column's non-zero rows (ascending) are cut into runs of at most d; the runs,
    longest first, fill the blocks in order; d is the one that needs the fewest steps of
    the blocks (a block runs as long as its longest lane). A column cut into several runs
    is summed run by run (first run stored, later ones added)."""
    ny = Wg.shape[1]
    cols = [np.flatnonzero(Wg[:, c]) for c in range(ny)]
    longest = max(1, max(len(r) for r in cols))
    best = None
    for d in range(longest, 0, -1):
        lanes = [(c, rows[k:k + d]) for c, rows in enumerate(cols)
                 for k in range(0, max(len(rows), 1), d)]
        lanes.sort(key=lambda ln: -len(ln[1]))  # stable: runs of a column keep their order
        blocks = [lanes[k:k + MAP_LANES] for k in range(0, len(lanes), MAP_LANES)]
        cost = sum(len(blk[0][1]) for blk in blocks) + len(blocks)
        if best is None or cost < best[0]:
            best = (cost, blocks)
    return best[1]


def _modal_mask(n_in: int, ny: int) -> np.ndarray:
    """Where a map of modal structure may be non-zero: W (2r + 6, 2r + 5), rows [q, q',
    inputs], columns [q, q', outputs]; mode i's rows reach columns i, r + i and the five
    outputs, the six input rows every column."""
    r = (n_in - 6) // 2
    mask = np.zeros((n_in, ny), bool)
    for i in range(r):
        for j in (i, r + i):
            mask[j, [i, r + i]] = True
            mask[j, 2 * r:] = True
    mask[2 * r:] = True
    return mask


def _is_modal(Wg) -> bool:
    """Whether the map W (n_in, ny) has the modal structure :func:`_map_modal` runs."""
    n_in, ny = Wg.shape
    if n_in < 6 or (n_in - 6) % 2 or ny != n_in - 1:
        return False
    return not np.any((np.asarray(Wg) != 0.0) & ~_modal_mask(n_in, ny))


def _modal_weights(Wg: np.ndarray) -> list[float]:
    """W in :func:`_map_modal`'s order: inputs -> outputs [o][k], then per mode i: column
    i from (q_i, q'_i, the inputs), column r + i the same, the outputs from q_i, from q'_i."""
    r = (Wg.shape[0] - 6) // 2
    ins = range(2 * r, 2 * r + 6)
    outs = range(2 * r, 2 * r + 5)
    words = [float(Wg[k, o]) for o in outs for k in ins]
    for i in range(r):
        for c in (i, r + i):
            words += [float(Wg[i, c]), float(Wg[r + i, c])] + [float(Wg[k, c]) for k in ins]
        words += [float(Wg[i, o]) for o in outs] + [float(Wg[r + i, o]) for o in outs]
    assert len(words) == 30 + MODAL_WEIGHTS * r
    return words


def _modal_table(W, E) -> np.ndarray:
    """The leg maps W (G, n_in, ny) and E (G, 2, ny) packed for :func:`_map_modal` or
    :func:`_map_legs`: one float64 array, its int64 entries stored bit for bit. Layout:
    [ny, n_in, G, offset of each rate]; then per rate of modal structure: -1, the offset
    of its E, the weights of :func:`_modal_weights`, E (2, ny); per other rate: the number
    of blocks, the offset of its E, the blocks of :func:`_lane_blocks` (each [T, columns,
    modes, T x lanes (byte offset of the X row, weight)]; a lane shorter than T is padded
    with zero terms in front, so its sum is the same), E (2, ny)."""
    n_g, n_in, ny = W.shape
    words: list = [ny, n_in, n_g] + [0] * n_g
    for g in range(n_g):
        words[3 + g] = len(words)
        if _is_modal(W[g]):
            at_e = len(words) + 1
            words += [-1, 0] + _modal_weights(np.asarray(W[g], float))
            words[at_e] = len(words)
            words += [float(e) for e in np.asarray(E[g], float).reshape(-1)]
            continue
        blocks = _lane_blocks(np.asarray(W[g], float))
        at_e = len(words) + 1
        words += [len(blocks), 0]
        stored: set[int] = set()
        for blk in blocks:
            n_t = len(blk[0][1])
            cols, modes = [0] * MAP_LANES, [2] * MAP_LANES
            for k, (c, _) in enumerate(blk):
                cols[k], modes[k] = c, (1 if c in stored else 0)
                stored.add(c)
            words += [n_t] + cols + modes
            for t in range(n_t):
                for k in range(MAP_LANES):
                    if k < len(blk):
                        c, rows = blk[k]
                        tt = t - (n_t - len(rows))
                    if k >= len(blk) or tt < 0:
                        words += [0, 0.0]
                    else:
                        j = int(rows[tt])
                        words += [32 * j, float(W[g, j, c])]  # X rows are 4 doubles apart
        words[at_e] = len(words)
        words += [float(e) for e in np.asarray(E[g], float).reshape(-1)]
    mt = np.zeros(len(words))
    mi = mt.view(np.int64)
    for k, x in enumerate(words):
        if isinstance(x, float):
            mt[k] = x
        else:
            mi[k] = x
    return mt


def _pack(*arrays) -> np.ndarray:
    """float64 and int64 arrays in one float64 array (ints bit for bit) behind a header of
    (offset, size) per array; :func:`_unpack` takes them apart in the kernel."""
    n = len(arrays)
    out = np.zeros(2 * n + sum(a.size for a in arrays))
    head = out[:2 * n].view(np.int64)
    at = 2 * n
    for k, a in enumerate(arrays):
        head[2 * k] = at
        head[2 * k + 1] = a.size
        out[at:at + a.size] = a.view(np.float64) if a.dtype == np.int64 else a
        at += a.size
    return out

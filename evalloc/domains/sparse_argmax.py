"""The action a network takes, computed faster than a full forward pass and bit for bit the same.

A domain kernel that takes the argmax of a network's outputs every step (server job
scheduling: 200 steps, 16 outputs) need not run :func:`evalloc.networks.forward_into`
in full. Three savings, each exact:

1. **Zero inputs are skipped.** Most of scheduling's 16 inputs are 0 at any step (about
   5 are not). An output's sum ``bias + sum_j w_j * value(source_j)`` is formed in the
   order of its incoming connections, as the reference does; its leading run of
   connections from inputs in ascending input order (every input-to-output link of a
   NEAT genome) is kept as a dense row, and only the nonzero inputs' terms are added,
   in ascending order, then the remaining connections in their order. The dropped
   terms are ``w * 0`` and the added ones ``0 * x`` (a dense row's gaps), both a signed
   zero when the weights are finite, and ``s + (+-0) == s`` for every ``s`` except that
   the sign of a zero sum may flip. A zero's sign never reaches an action: the
   activations map +0 and -0 to equal values, a zero times a finite weight is again a
   zero, and the argmax compares with ``>``, for which +0 == -0. Networks with a
   non-finite weight or bias (where ``inf * 0`` is NaN) take the reference pass.
2. **Only the candidates' outputs are summed.** Outputs the argmax may not pick (empty
   pairs when the action is masked) are never formed. Hidden nodes are evaluated
   exactly as in the reference (their values feed the outputs).
3. **The sigmoid is not evaluated where it cannot change the choice.** When every
   output is a terminal node (no connection leaves it) with NEAT's steepened sigmoid
   ``y = 1 / (1 + exp(-4.9 s))``, the choice is the first candidate with the largest
   ``y``. The sigmoid saturates (``y == 1.0`` exactly for ``s`` above about 7.5), so the
   largest ``s`` alone does not decide: a candidate with a smaller ``s`` may tie at
   1.0 and come first. :func:`sigmoid_argmax` therefore evaluates ``y`` exactly for
   every candidate that could tie with the largest sum ``s_max`` and skips only those
   provably below it:

   - ``s_max >= 7.6``: ``exp(-4.9 * 7.6) = 6.7e-17`` is below half an ulp of 1
     (``2**-53 = 1.1e-16``), so ``1 + exp(...)`` rounds to 1 and ``y == 1.0``; the answer
     is the first candidate with ``y == 1.0``. Every ``s >= 7.6`` has it, no ``s < 7.4``
     has it (``exp(-4.9 * 7.4) = 1.8e-16`` rounds ``1 + exp(...)`` up to ``1 + 2**-52``;
     the boundary is at ``s = 7.4973``), so ``y`` is evaluated only for sums in
     ``[7.4, 7.6)``.
   - otherwise a candidate with ``s_max - s > tol``, ``tol = 1e-14 (1 + |s_max|)
     (1 + exp(4.9 s_max))`` (the exponential bounded from above by a table), has a
     strictly smaller ``y``: its ``exp(-4.9 s)`` exceeds the largest one's by a factor
     of at least ``1 + 4.9 tol`` less the rounding of ``4.9 s`` (relative 2**-53 of
     ``|s|``) and of ``exp`` (under one ulp in glibc), so ``1 + exp(...)`` is larger by a
     relative ``4.8e-14 (1 + |s_max|)`` at least, over 200 ulps, while rounding
     ``1 + exp(...)`` and the division move the two outputs by 5 ulps at most (4.5e-16
     relative where ``y`` is subnormal); the order stays. With one candidate left, it
     is the answer without any exponential; with several, their ``y`` are evaluated
     and compared as the reference does. NaN sums, or ``s_max`` so low that ``y``
     underflows, take the full evaluation.

   Outputs that are all terminal identity nodes (the linear and MLP policies of CMA-ES
   and the evolution strategy) need no activation: the argmax runs on the sums.
   Other output activations take the reference pass.
4. **Outputs are updated only where inputs changed, and the exact sums formed only when
   the update cannot decide.** A kernel whose inputs change a few at a time (scheduling:
   two to four of the 16 counts per step) keeps ``z = b + W x`` over the dense rows and
   adds ``W[:, i] * dx_i`` for each input that changed (:func:`build_increments` lays
   ``W`` out by input, so each update is one contiguous pass over the outputs). ``z``
   rounds differently from the forward pass, but by a known amount: with ``u = 2**-53``
   and ``K`` the largest ``|b_o| + sum_i |w_oi| X + sum_tail |w_j| V_j`` (``X`` the
   largest input, ``V_j`` the largest value of the tail's source: ``X`` for an input, 1
   for a sigmoid or tanh node), the forward pass's sum is within ``(n + 1) u K`` of the
   real one (n terms, the standard bound on a recursive sum), and ``z`` plus the tail
   within ``4 u K`` per update (the rounding of ``dx``, of the product and of the sum)
   plus ``(n + 1) u K``. :func:`certified` takes the answer from ``z`` when the
   largest output beats the next by more than twice that error (and, for sigmoid
   outputs, by more than the sigmoid's tolerance of point 3, or is saturated while
   every earlier candidate is provably not), which holds at almost every step; it
   answers "undecided" otherwise (near ties, exact ties, NaN, unbounded tail sources),
   and the kernel takes :func:`planned_argmax`, the exact sums. The bounds are used
   with a factor of two to spare.

The plan of a network (:func:`build_plan`) is made once per network and reused for every
step; tests/domains and tests/test_sparse_argmax.py compare the results with the
reference on random networks with hidden nodes, saturating weights and ties.
"""

from __future__ import annotations

import numba
import numpy as np

from evalloc.domains.base import argmax_prefers
from evalloc.networks import IDENTITY, SIGMOID, SIGMOID_SLOPE, TANH, activate

# Plan kinds: how the outputs' argmax is taken.
REFERENCE = 0  # forward_into in full, then the masked argmax
IDENTITY_OUTPUTS = 1  # terminal identity outputs: argmax of the sums
SIGMOID_OUTPUTS = 2  # terminal sigmoid outputs: sigmoid_argmax of the sums

SATURATED = 7.6  # sums at or above give y == 1.0 exactly
MAYBE_SATURATED = 7.4  # sums below give y < 1.0
LOWEST_SUM = -140.0  # below, y may underflow: evaluate every candidate
_BUCKETS = 16  # table entries per unit of s
# _EXP_BOUND[j] >= exp(4.9 s) for every s in [LOWEST_SUM + j / 16, LOWEST_SUM + (j + 1) / 16),
# with 1% to spare for the rounding of the bucket index.
_EXP_BOUND = 1.01 * np.exp(
    SIGMOID_SLOPE
    * (LOWEST_SUM + (np.arange(int((SATURATED - LOWEST_SUM) * _BUCKETS) + 2) + 1) / _BUCKETS)
)
_TOLERANCE = 1e-14  # 20 times what the bound in the module docstring needs


@numba.njit(cache=True, error_model="numpy")
def build_plan(n_inputs, order, conn_ptr, sources, weights, bias, activation, outputs):
    """The plan of a network (arrays as :meth:`evalloc.networks.Network.arrays` gives them).

    Returns:
        ``(kind, hidden, w_out, b_out, tail_ptr, tail_src, tail_w, seen, hidden_value)``:
        the kind (``REFERENCE``, ``IDENTITY_OUTPUTS``, ``SIGMOID_OUTPUTS``); positions in
        ``order`` of the nodes that are not outputs, in evaluation order; per output the
        dense row of its leading ascending input connections ``(n_outputs, n_inputs)``
        (0 where there is none) and its bias; the rest of its connections, in order, as
        CSR (``tail_ptr`` ``(n_outputs + 1,)``, sources, weights); and the hidden nodes'
        memo: the source value each connection last saw (``(n_connections,)``, NaN until
        then) and each hidden node's value for them. The memo makes a plan belong to one
        thread at a time.
    """
    n_nodes = bias.shape[0]
    n_eval = order.shape[0]
    n_out = outputs.shape[0]
    position = np.full(n_nodes, -1, dtype=np.int64)
    for k in range(n_eval):
        position[order[k]] = k
    is_source = np.zeros(n_nodes, dtype=np.bool_)
    for j in range(sources.shape[0]):
        is_source[sources[j]] = True
    is_output = np.zeros(n_nodes, dtype=np.bool_)
    kind = SIGMOID_OUTPUTS if activation[outputs[0]] == SIGMOID else IDENTITY_OUTPUTS
    for o in range(n_out):
        node = outputs[o]
        is_output[node] = True
        terminal = position[node] >= 0 and not is_source[node]
        same = activation[node] == activation[outputs[0]]
        if not (terminal and same and activation[node] in (SIGMOID, IDENTITY)):
            kind = REFERENCE
    for j in range(weights.shape[0]):
        if not np.isfinite(weights[j]):
            kind = REFERENCE
    for i in range(n_nodes):
        if not np.isfinite(bias[i]):
            kind = REFERENCE

    n_hidden = 0
    for k in range(n_eval):
        n_hidden += not is_output[order[k]]
    hidden = np.empty(n_hidden, dtype=np.int64)
    h = 0
    for k in range(n_eval):
        if not is_output[order[k]]:
            hidden[h] = k
            h += 1

    w_out = np.zeros((n_out, n_inputs))
    b_out = np.zeros(n_out)
    split = np.zeros(n_out, dtype=np.int64)  # first connection of each output's tail
    tail_ptr = np.zeros(n_out + 1, dtype=np.int64)
    for o in range(n_out):
        k = position[outputs[o]]
        n_tail = 0
        if k >= 0:
            j = conn_ptr[k]
            last = -1
            while j < conn_ptr[k + 1] and last < sources[j] < n_inputs:
                w_out[o, sources[j]] = weights[j]
                last = sources[j]
                j += 1
            split[o] = j
            n_tail = conn_ptr[k + 1] - j
            b_out[o] = bias[outputs[o]]
        tail_ptr[o + 1] = tail_ptr[o] + n_tail
    tail_src = np.empty(tail_ptr[n_out], dtype=np.int64)
    tail_w = np.empty(tail_ptr[n_out])
    for o in range(n_out):
        k = position[outputs[o]]
        if k >= 0:
            for t in range(tail_ptr[o + 1] - tail_ptr[o]):
                tail_src[tail_ptr[o] + t] = sources[split[o] + t]
                tail_w[tail_ptr[o] + t] = weights[split[o] + t]
    seen = np.full(sources.shape[0], np.nan)
    hidden_value = np.empty(n_hidden)  # right at once for a node without connections
    for h in range(n_hidden):
        hidden_value[h] = activate(activation[order[hidden[h]]], bias[order[hidden[h]]])
    return kind, hidden, w_out, b_out, tail_ptr, tail_src, tail_w, seen, hidden_value


@numba.njit(cache=True, error_model="numpy", inline="always")
def planned_argmax(
    kind,
    hidden,
    w_out,
    b_out,
    tail_ptr,
    tail_src,
    tail_w,
    seen,
    hidden_value,
    order,
    conn_ptr,
    sources,
    weights,
    bias,
    activation,
    values,
    nz,
    m,
    cand,
    n_cand,
    sums,
):
    """The first argmax, over the outputs ``cand[:n_cand]``, of a network with a non-reference plan.

    The plan's arrays (:func:`build_plan`, unpacked: a kernel unpacks the tuple once per
    episode, not once per step, which would cost reference counting every step), then
    the network's. ``values[:n_inputs]`` holds the inputs, ``nz[:m]`` the indices of the
    nonzero ones in ascending order, ``cand[:n_cand]`` the candidate outputs in ascending
    order; ``values`` and ``sums`` (``(n_outputs,)``) are also scratch. Returns -1
    without candidates. Inlined into the kernels' step loops.
    """
    update_hidden(
        hidden, seen, hidden_value, order, conn_ptr, sources, weights, bias, activation, values
    )
    # The largest sum, the first candidate with it and the second largest sum (== the
    # largest on a tie) as the sums are formed, without branches on the data: these
    # comparisons are unpredictable and run every step.
    top = -np.inf
    second = -np.inf
    first = -1
    has_nan = False
    for t in range(n_cand):
        o = cand[t]
        s = b_out[o]
        for u in range(m):
            i = nz[u]
            s += w_out[o, i] * values[i]
        for j in range(tail_ptr[o], tail_ptr[o + 1]):
            s += tail_w[j] * values[numba.uint64(tail_src[j])]
        sums[o] = s
        has_nan |= s != s
        second = max(second, min(top, s))
        first = o if s > top else first
        top = max(top, s)
    if kind != SIGMOID_OUTPUTS:
        return _first_argmax(sums, cand, n_cand)
    if has_nan or not LOWEST_SUM < top < SATURATED:
        return sigmoid_argmax(sums, cand, n_cand)
    tolerance = _tolerance(top)
    if top - second > tolerance:  # every other candidate's output is smaller
        return first
    return _sigmoid_first_argmax(sums, cand, n_cand, tolerance, top)


@numba.njit(cache=True, error_model="numpy", inline="always")
def update_hidden(
    hidden, seen, hidden_value, order, conn_ptr, sources, weights, bias, activation, values
):
    """Put every hidden node's value in ``values`` (the plan's ``hidden``, ``seen`` and
    ``hidden_value``, then the network's arrays), evaluating a node only when a source
    changed."""
    for h in range(hidden.shape[0]):
        # A hidden node's value is a function of its sources' values: evaluated (exactly
        # as forward_into) only when one of them differs from what it saw last time. (A
        # zero that changed sign compares equal; it could only flip the sign of a zero.)
        k = hidden[h]
        node = order[k]
        changed = False
        for j in range(conn_ptr[k], conn_ptr[k + 1]):
            v = values[numba.uint64(sources[j])]
            changed |= v != seen[j]
            seen[j] = v
        if changed:
            s = bias[node]
            for j in range(conn_ptr[k], conn_ptr[k + 1]):
                s += weights[j] * values[numba.uint64(sources[j])]
            hidden_value[h] = activate(activation[node], s)
        values[node] = hidden_value[h]


UNDECIDED = -2  # saturated_choice's answer when it cannot tell: take the exact sums


@numba.njit(cache=True, error_model="numpy")
def build_increments(n_inputs, input_bound, plan, activation):
    """What :func:`approximate_argmax` and :func:`certified` need beside a plan (module
    docstring, point 4).

    Args:
        n_inputs: the network's inputs.
        input_bound: the largest magnitude an input takes.
        plan: the network's :func:`build_plan`.
        activation: the network's activation codes.

    Returns:
        ``(w_by_input, err_unit, err_base)``: the plan's dense rows by input,
        ``(n_inputs, n_outputs)``; the error bound's growth per update of ``z``,
        ``err_unit``, and its part for forming the sums, ``err_base`` (the bound after
        n updates is ``err_base + n err_unit``); both ``inf`` when no bound holds (a
        reference plan, a tail from a node of unbounded value, sums that overflow).
    """
    kind, _, w_out, b_out, tail_ptr, tail_src, tail_w, _, _ = plan
    n_out = b_out.shape[0]
    w_by_input = np.ascontiguousarray(w_out.T)
    largest = 0.0
    terms = 0
    for o in range(n_out):
        k = abs(b_out[o])
        for i in range(n_inputs):
            k += abs(w_out[o, i]) * input_bound
        for j in range(tail_ptr[o], tail_ptr[o + 1]):
            src = tail_src[j]
            if src < n_inputs:
                bound = input_bound
            elif activation[src] == SIGMOID or activation[src] == TANH:
                bound = 1.0
            else:
                bound = np.inf
            k += abs(tail_w[j]) * bound
        largest = max(largest, k)
        terms = max(terms, 1 + n_inputs + tail_ptr[o + 1] - tail_ptr[o])
    if kind == REFERENCE or not largest < np.inf:
        return w_by_input, np.inf, np.inf
    u = 2.0**-52 * largest  # twice u K: the factor of two to spare
    return w_by_input, 4.0 * u, (2.0 * terms + 4.0) * u


@numba.njit(cache=True, error_model="numpy", inline="always")
def approximate_argmax(z, tail_ptr, tail_src, tail_w, values, cand, n_cand, approx):
    """``(first, top)``: the first of the outputs ``cand[:n_cand]`` (ascending) with the
    largest approximate sum, ``z`` (the dense part kept by updates) plus the tail over
    ``values`` (the inputs and hidden values), and that sum; ``(-1, -inf)`` if none is
    above -inf. Fills ``approx`` (``(n_outputs,)``) with the sums, -inf for the outputs
    that are no candidates, for :func:`certified`."""
    approx[:] = -np.inf
    top = -np.inf
    first = -1
    for t in range(n_cand):
        o = cand[t]
        a = z[o]
        for j in range(tail_ptr[o], tail_ptr[o + 1]):
            a += tail_w[j] * values[numba.uint64(tail_src[j])]
        approx[o] = a
        if a > top:
            top = a
            first = o
    return first, top


@numba.njit(cache=True, error_model="numpy", inline="always")
def certified(kind, first, top, err, approx):
    """Whether output ``first`` is the first argmax for sure: ``approx`` holds every
    output's approximate sum (-inf for an output that is no candidate), ``top`` the
    largest, first reached at ``first`` (-1 if none is above -inf), and ``err`` bounds
    their error. It is when every other output's sum is below a threshold that makes its
    output smaller for sure (not decided here: saturated sigmoids, see
    :func:`saturated_choice`). The test counts the outputs not below the threshold
    without a branch (vectorized): a branch per output, or a running second largest sum,
    put a chain of dependent instructions on every step's critical path."""
    if first < 0:
        return False
    if kind != SIGMOID_OUTPUTS:
        threshold = top - 2.0 * err
    else:
        low, high = top - err, top + err
        if not (LOWEST_SUM < low and high < SATURATED):
            return False
        # Every sum within err of top lies in (LOWEST_SUM, SATURATED): point 3's tolerance.
        bound = _EXP_BOUND[int((high - LOWEST_SUM) * _BUCKETS)]
        tolerance = _TOLERANCE * (1.0 + max(abs(low), abs(high))) * (1.0 + bound)
        threshold = low - err - tolerance
    above = 0  # first and the outputs that may reach it (NaN is not below)
    for o in range(approx.shape[0]):
        above += not approx[o] < threshold
    return above == 1


@numba.njit(cache=True, error_model="numpy", inline="always")
def saturated_choice(err, approx):
    """With sigmoid outputs whose largest sum is ``SATURATED`` or more for sure: the first
    output (ascending) whose output is 1.0 for sure, if every earlier one is below 1.0
    for sure, else :data:`UNDECIDED`. ``approx`` and ``err`` as for :func:`certified`."""
    for o in range(approx.shape[0]):
        a = approx[o]
        if a - err >= SATURATED:
            return o
        if not a + err < MAYBE_SATURATED:  # it may be 1.0 or not, or NaN
            return UNDECIDED
    return UNDECIDED


@numba.njit(cache=True, error_model="numpy", inline="always")
def _tolerance(top):
    """How far below ``top`` (``LOWEST_SUM < top < SATURATED``) a sum must be for its
    sigmoid to be smaller for sure (module docstring)."""
    bound = _EXP_BOUND[int((top - LOWEST_SUM) * _BUCKETS)]
    return _TOLERANCE * (1.0 + abs(top)) * (1.0 + bound)


@numba.njit(cache=True, error_model="numpy", inline="always")
def _first_argmax(values, cand, n_cand):
    """``masked_argmax`` over ``values[cand[:n_cand]]``: the first maximum, NaN counting as one."""
    best = -1
    for t in range(n_cand):
        i = cand[t]
        if best < 0 or argmax_prefers(values[i], values[best]):
            best = i
    return best


@numba.njit(cache=True, error_model="numpy", inline="always")
def sigmoid_argmax(sums, cand, n_cand):
    """The first argmax of ``sigmoid(sums[cand[:n_cand]])``, evaluating few sigmoids.

    Exactly ``masked_argmax`` of the sigmoid outputs (see the module docstring for why
    the skipped candidates cannot be the answer). ``cand`` ascending; -1 if empty.
    """
    if n_cand == 0:
        return -1
    # The largest sum and the second largest (== the largest on a tie), without branches
    # on the data: the comparisons here are unpredictable and run every step.
    top = -np.inf
    second = -np.inf
    has_nan = False
    for t in range(n_cand):
        s = sums[cand[t]]
        has_nan |= s != s
        second = max(second, min(top, s))
        top = max(top, s)
    if has_nan or not top > LOWEST_SUM:
        return _sigmoid_first_argmax(sums, cand, n_cand, np.inf)
    if top >= SATURATED:  # the largest output is exactly 1.0: the first candidate at 1.0
        for t in range(n_cand):
            s = sums[cand[t]]
            if s >= SATURATED or (s >= MAYBE_SATURATED and activate(SIGMOID, s) == 1.0):
                return cand[t]
        return _sigmoid_first_argmax(sums, cand, n_cand, np.inf)  # not reached
    tolerance = _tolerance(top)
    if top - second > tolerance:  # every other candidate's output is smaller
        for t in range(n_cand):
            if sums[cand[t]] == top:
                return cand[t]
    return _sigmoid_first_argmax(sums, cand, n_cand, tolerance, top)


@numba.njit(cache=True, error_model="numpy", inline="always")
def _sigmoid_first_argmax(sums, cand, n_cand, tolerance, top=0.0):
    """The first argmax of the sigmoids of the candidates within ``tolerance`` of ``top``."""
    best = -1
    best_y = 0.0
    for t in range(n_cand):
        s = sums[cand[t]]
        if top - s > tolerance:
            continue
        y = activate(SIGMOID, s)
        if best < 0 or argmax_prefers(y, best_y):
            best = cand[t]
            best_y = y
    return best

"""``lct_common.jit.unowned``: the same array without its owner, so that the views a kernel makes of it
cost no reference count (the filters' and the estimator FMUs' steps take their buffers this way)."""

import re

import numpy as np
import pytest

from lct_common.jit import JIT_ENABLED, njit, unowned

pytestmark = pytest.mark.skipif(not JIT_ENABLED, reason="unowned is a compiled intrinsic")


@njit(cache=False)
def _write_through_views(a, v):
    b = unowned(a)
    row = b[1]
    block = b[0:2, 1:3]
    row[0] = v
    block[0, 0] = 2.0 * v
    return b[1, 0] + b[0, 1]


@njit(cache=False)
def _normalise(v):
    s = 0.0
    for i in range(v.shape[0]):
        s += v[i] * v[i]
    if s > 1e300:
        raise ValueError("too large")  # a callee that can raise: numba keeps the counts around its calls
    for i in range(v.shape[0]):
        v[i] /= s


def _kernel(take):
    @njit(cache=False)
    def kernel(a, xs):
        a = take(a)
        r = a[1]
        q = a[2:4]
        for i in range(a.shape[0]):
            if xs[i] > 0:
                _normalise(r)
            else:
                _normalise(q[0])
        return r[0] + q[0, 0]

    return kernel


@njit(inline="always")
def _itself(a):
    return a


def _counts_of(kernel, arg):
    """The reference-count calls on the owner of argument ``arg`` in the kernel's optimised code."""
    ir = kernel.inspect_llvm(kernel.signatures[0])
    body = ir[ir.index("define"):]
    body = body[:body.index("\n}\n")]  # the kernel's own function, the first one defined
    return re.findall(rf"call void @NRT_(?:incref|decref)\((?:ptr|i8\*) %arg\.{arg}\.0\)", body)


def test_the_data_shape_and_writes_are_those_of_the_array():
    a = np.arange(12.0).reshape(3, 4)
    assert _write_through_views(a, 5.0) == 15.0
    assert a[1, 0] == 5.0 and a[0, 1] == 10.0
    assert a.shape == (3, 4) and a[2, 3] == 11.0


def test_a_kernel_on_an_unowned_array_counts_no_reference():
    """The views a kernel makes of an unowned array, and its passes of them to a callee, leave no
    reference-count call on the array's owner in the optimised code; the same kernel on the array itself
    counts the owner's references (so the check can see them)."""
    xs = np.array([1.0, -1.0, 1.0, -1.0, 1.0, 1.0])
    results = []
    for take in (_itself, unowned):
        k = _kernel(take)
        results.append(k(np.ones((6, 2)), xs))
    owned, free = _kernel(_itself), _kernel(unowned)
    owned(np.ones((6, 2)), xs)
    free(np.ones((6, 2)), xs)
    assert results[0] == results[1]
    assert _counts_of(owned, "a"), "the check would not see a reference count"
    assert _counts_of(free, "a") == []
    assert _counts_of(free, "xs"), "an owned argument is still counted"


def test_only_arrays_are_taken():
    from numba.core.errors import TypingError

    @njit(cache=False)
    def f(x):
        return unowned(x)

    with pytest.raises(TypingError):
        f(1.0)

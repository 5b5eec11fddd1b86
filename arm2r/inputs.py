"""Parsing of the core's inputs: one set of rules for every public function of arm2r.

Every argument is parsed once, at the edge of the core, by one of these functions; past them
the core sees plain finite floats or float64 arrays of shape (..., 2). Anything else is a
``ValueError`` that names the argument: strings (``'0.3'``) and bools are not numbers, integers
too large for a float (``10**400``) are out of range, NaN and infinities are not finite.

The rules:

* a *number* is a real number that is not a bool (int, float, numpy scalars), converted to a
  finite float;
* a *pair* is one configuration: a sequence or ndarray of shape (2,) of numbers;
* a *batch* is an array-like of numbers of shape (..., 2) (a pair is a batch of shape (2,)).

Example:
    >>> as_pair('q', (0.3, 1))
    (0.3, 1.0)
    >>> as_pair('q', [[0.0, 1.0], [2.0, 3.0]]) is None   # batch-shaped: the caller's batch path
    True
    >>> as_number('l1', '0.3')
    Traceback (most recent call last):
    ...
    ValueError: l1 must be a real number, not str ('0.3')
    >>> as_batch('q', [10**400, 0.0])
    Traceback (most recent call last):
    ...
    ValueError: q is out of the float range (an integer of 401 digits)
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence

import numpy as np

_F64 = np.dtype(np.float64)
_NDARRAY = np.ndarray
#: ndarray kinds that hold numbers: signed / unsigned integers and floats (not bool, complex,
#: strings or objects).
_NUMERIC_KINDS = frozenset('iuf')


def _short(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + '...'


def as_number(name: str, value: object, *, finite: bool = True) -> float:
    """``value`` as a float; ValueError naming ``name`` for anything that is not a real number.

    ``finite=False`` admits +-inf (joint limits); NaN is never a number here.
    """
    if type(value) is float:
        x = value
    else:
        if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
            raise ValueError(f'{name} must be a real number, not {type(value).__name__} '
                             f'({_short(value)})')
        try:
            x = float(value)
        except OverflowError:
            digits = len(str(abs(int(value))))  # type: ignore[call-overload]
            raise ValueError(f'{name} is out of the float range (an integer of {digits} '
                             f'digits)') from None
    if x != x or (finite and x - x != 0.0):
        raise ValueError(f'{name} must be finite (got {x!r})')
    return x


def as_pair(name: str, value: object) -> tuple[float, float] | None:
    """One configuration as two finite floats, or None when ``value`` is batch-shaped.

    Raises ValueError (naming ``name``) for a pair of non-numbers or non-finite numbers and for
    anything that is neither a pair nor array-like.
    """
    kind = type(value)
    if kind is tuple or kind is list:
        if len(value) == 2:  # type: ignore[arg-type]
            a, b = value  # type: ignore[misc]
            if type(a) is float and type(b) is float and (a - a) + (b - b) == 0.0:
                return a, b
            if not (isinstance(a, Sequence | np.ndarray) or isinstance(b, Sequence | np.ndarray)):
                return as_number(f'{name}[0]', a), as_number(f'{name}[1]', b)
        return None
    if kind is np.ndarray:
        if value.shape == (2,) and value.dtype is _F64:  # type: ignore[union-attr]
            a, b = value.tolist()  # type: ignore[union-attr]
            if (a - a) + (b - b) == 0.0:
                return a, b
            as_number(f'{name}[0]', a)
            as_number(f'{name}[1]', b)
        return None
    if isinstance(value, str | bytes) or not hasattr(value, '__len__') and not hasattr(
            value, '__array__'):
        raise ValueError(f'{name} must be a pair of numbers or an array of shape (..., 2), not '
                         f'{type(value).__name__} ({_short(value)})')
    return None


def finite_pairs3(a: object, b: object, c: object) -> tuple[float, ...] | None:
    """The fast path of ``as_pair`` for three arguments: the six plain floats when ``a, b, c``
    are all float64 ndarrays of shape (2,) with finite entries, else None (then each is parsed
    with :func:`as_pair`, which returns the same floats or raises its error). Pinned to
    ``as_pair`` by test_dynamics.py.

    Three attribute checks per array and one finiteness check of the sum (a NaN or infinity
    makes it non-finite; a finite sum that overflows only sends the call to ``as_pair``): the
    single-call array API's argument handling, ~3x less than three ``as_pair`` calls.
    """
    if (a.__class__ is _NDARRAY and b.__class__ is _NDARRAY and c.__class__ is _NDARRAY
            and a.dtype is _F64 and b.dtype is _F64 and c.dtype is _F64  # type: ignore[attr-defined]
            and a.size + b.size + c.size == 6):  # type: ignore[attr-defined]
        try:
            # (2,) arrays give two floats; other shapes of size 2 a nested list or one element,
            # which the unpacking or the sum refuses. The sizes bound what tolist() builds.
            a1, a2 = a.tolist()  # type: ignore[attr-defined]
            b1, b2 = b.tolist()  # type: ignore[attr-defined]
            c1, c2 = c.tolist()  # type: ignore[attr-defined]
            x = a1 + a2 + b1 + b2 + c1 + c2
            if x - x == 0.0:
                return a1, a2, b1, b2, c1, c2
        except (TypeError, ValueError):
            pass
    return None


def as_batch(name: str, value: object) -> np.ndarray:
    """``value`` as a float64 array of shape (2,) or (..., 2) of finite numbers, or ValueError."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as err:
        raise ValueError(f'{name} must be numbers of shape (2,) or (..., 2): {err}') from None
    if arr.dtype.kind not in _NUMERIC_KINDS:
        if arr.dtype.kind != 'O':
            raise ValueError(f'{name} must be numbers, not an array of {arr.dtype} '
                             f'({_short(value)})')
        flat = [as_number(name, v) for v in arr.ravel().tolist()]  # big ints, mixed types
        arr = np.array(flat, dtype=np.float64).reshape(arr.shape)
    else:
        arr = arr.astype(np.float64, copy=False)
    if arr.ndim == 0 or arr.shape[-1] != 2:
        raise ValueError(f'{name} must have shape (2,) or (..., 2) (got shape {arr.shape})')
    with np.errstate(over='ignore', invalid='ignore'):
        total = float(np.sum(arr))
    if total - total != 0.0 and not np.isfinite(arr).all():
        index = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise ValueError(f'{name} must be finite (got {arr[index]!r} at index {index})')
    return arr


def as_batches(names: Sequence[str], values: Sequence[object]) -> list[np.ndarray]:
    """Each value :func:`as_batch`, broadcast against each other; ValueError naming the shapes."""
    arrays = [as_batch(n, v) for n, v in zip(names, values, strict=True)]
    try:
        return list(np.broadcast_arrays(*arrays))
    except ValueError:
        shapes = ', '.join(f'{n} {a.shape}' for n, a in zip(names, arrays, strict=True))
        raise ValueError(f'shapes do not broadcast: {shapes}') from None


def as_count(name: str, value: object, minimum: int = 0) -> int:
    """An integer >= ``minimum`` (bools and floats with a fraction refused), or ValueError."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Integral):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        else:
            raise ValueError(f'{name} must be an integer, not {type(value).__name__} '
                             f'({_short(value)})')
    n = int(value)  # type: ignore[arg-type]
    if n < minimum:
        raise ValueError(f'{name} must be >= {minimum} (got {n})')
    return n


__all__ = ['as_batch', 'as_batches', 'as_count', 'as_number', 'as_pair', 'finite_pairs3']

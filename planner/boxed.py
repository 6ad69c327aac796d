"""One object standing for a kernel bundle where Python hands it to a compiled function.

numba types a NamedTuple argument field by field on every call from Python (about 0.2 us a
field: 18 us instead of 8 us per call for the search's four bundles, measured), while it types
a StructRef by one attribute (about 1.5 us). A bundle that Python passes again and again (the
search's, once per chunk of iterations; the risk model's, once per path checked) is wrapped
once with ``boxed``, and the kernel Python calls reads ``.value`` and passes the bundle on to
the kernels that take it as it is.
"""

from __future__ import annotations

from numba import njit, types
from numba.experimental import structref


@structref.register
class BoxedType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(t)) for name, t in fields)


class Boxed(structref.StructRefProxy):
    """A bundle (``value``) behind one numba type (module docstring); made by ``boxed``."""


structref.define_proxy(Boxed, BoxedType, ["value"])


@njit(cache=True, nogil=True)
def boxed(value):
    """``value`` (a kernel bundle) wrapped in a ``Boxed``; compiled and cached here, where the
    proxy's own constructor would compile afresh in every process."""
    return Boxed(value)

"""Taichi fields placed in one SNode tree.

Each ``ti.field(shape=...)`` made after a kernel has run opens an SNode tree of its own, and a
process has a fixed number of them: Taichi segfaults past the limit instead of raising. An owner of
many fields (the hull's constants and state, a propulsion model's per-drive constants) places them
under one ``ti.FieldsBuilder``.
"""

import numpy as np

from taichi_ocean.runtime import ti


class FieldTree:
    """Dense fields placed under one ``ti.FieldsBuilder`` (one SNode tree), filled with their
    initial values once the tree is finalised."""

    def __init__(self) -> None:
        self._builder = ti.FieldsBuilder()
        self._initial = []

    def _place(self, field, shape: tuple[int, ...]) -> None:
        self._builder.dense(ti.axes(*range(len(shape))), shape).place(field)

    def field(self, dtype, values: np.ndarray | None = None, shape: tuple[int, ...] = ()):
        """A scalar field holding ``values`` (its shape), or of ``shape`` (zeros)."""
        field = ti.field(dtype)
        self._place(field, values.shape if values is not None else shape)
        if values is not None:
            self._initial.append((field, values))
        return field

    def vectors(self, dtype, values: np.ndarray):
        """A field of vectors holding ``values`` (n, k), one array per component (SOA)."""
        field = ti.Vector.field(values.shape[-1], dtype)
        for component in range(values.shape[-1]):
            self._place(field.get_scalar_field(component), values.shape[:-1])
        self._initial.append((field, values))
        return field

    def records(self, members: dict, shape: tuple[int, ...]):
        """A field of structs (members stored together, AOS) of ``shape``."""
        field = ti.Struct.field(members)
        self._place(field, shape)
        return field

    def finalize(self):
        """Allocate the tree and fill the fields; returns the tree (kept alive by its owner)."""
        tree = self._builder.finalize()
        for field, values in self._initial:
            field.from_numpy(values)
        return tree

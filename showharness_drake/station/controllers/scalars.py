"""Scalar types the controllers support: double and AutoDiffXd (for
linearization). Not symbolic Expression: Diagram.Build would then trace the
controllers symbolically to find feedthrough, and a symbolic inverse of the
mass matrix does not finish."""

from pydrake.autodiffutils import AutoDiffXd

SCALARS = (float, AutoDiffXd)
# Both directions, as pydrake registers them for its own systems.
SCALAR_PAIRS = ((AutoDiffXd, float), (float, AutoDiffXd))

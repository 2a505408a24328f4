"""Array aliases shared by the physics modules (shapes in jaxtyping notation)."""

from jaxtyping import Array, ArrayLike, Bool, Float

Scalar = Float[Array, ""]
ScalarLike = Float[ArrayLike, ""] | float
Depths = Float[Array, " impacts"]
BatchDepths = Float[Array, "experiments impacts"]
Flag = Bool[Array, ""]

__all__ = ["Array", "ArrayLike", "BatchDepths", "Bool", "Depths", "Flag", "Float", "Scalar",
           "ScalarLike"]

"""Small numerical helpers shared by the physics modules."""

import jax.numpy as jnp


def safe_sqrt(x):
    """sqrt(max(x, 0)) with a finite derivative (0) where x <= 0.

    The "double where" keeps forward-mode autodiff (the sensitivity
    elasticities) free of 0/0 at a clamp such as zero voltage at standstill.
    """
    positive = x > 0.0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, x, 1.0)), 0.0)

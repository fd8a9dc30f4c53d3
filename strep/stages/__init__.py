"""The three stages of strep: acquire, adapt, compile (SPEC section 1)."""

"""Landing: drop tests, payload protection, E-L cross-validation, orientation maps (thesis ch. 3)."""

"""Category-level shape completion (Diffusion-SDF-like): data pipeline, model, training."""

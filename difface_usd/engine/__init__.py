"""The engine: torch models, diffusion, sampling, training, checkpoints, audio encoders. Never imports pxr."""

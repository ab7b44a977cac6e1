"""The engine: torch models, diffusion, sampling, training, checkpoints, audio encoders. Never imports pxr."""
import os

# OpenMP threads that spin while waiting turn every sampling step into a busy-wait when other
# processes share the cores (a render farm node, a DCC): measured here under load, a guided face
# step took 154 ms with spinning threads and 18 ms with passive ones. Only a default: a value set
# by the user wins, and it has no effect if torch was imported before the engine.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

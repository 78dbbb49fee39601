"""The sections of ``experiments/bench.py``, one module each (``common``: what they share). No
module loads JAX at import, so every key is checked before it loads."""

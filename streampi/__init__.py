"""StreamPI: streaming temporal memory for a single-frame pi0.5-style VLA policy."""

__version__ = "0.1.0"

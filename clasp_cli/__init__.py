"""clasp: learn what a robot can do from watching it (CLASP, Rybkin, Pertsch et al., ICLR 2019)."""

__version__ = "0.1.0"

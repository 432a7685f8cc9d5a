"""rrlfd: Residual Reinforcement Learning from Demonstrations (Alakuijala et al., 2021) in PyTorch."""

__version__ = "0.1.0"

__all__ = ["__version__"]

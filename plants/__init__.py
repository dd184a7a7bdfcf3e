"""The damped Euler-Bernoulli beam of the paper: model (plain NumPy) and engine blocks."""

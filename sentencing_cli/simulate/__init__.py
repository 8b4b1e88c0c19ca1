"""The paper's simulations: the tanh tracking example (adaptive control), Examples 1-4, the
theory diagnostics of Theorems 1 and 2, and their plots and output folders."""

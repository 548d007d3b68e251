"""The iterative BMI algorithm (paper Section IV-B, C): BMI steps on SDPs, iteration, Theorem 1."""

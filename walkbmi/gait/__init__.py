"""Gait generation: multi-domain direct collocation (CasADi + IPOPT), guess, gait files."""

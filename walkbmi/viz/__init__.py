"""Figures: stick figures (``stick``), the paper's Fig. 2 phase portraits and the Poincare
distance decay (``portraits``), and the Meshcat replay written as offline HTML (``replay``)."""

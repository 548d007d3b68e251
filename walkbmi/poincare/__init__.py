"""Poincare map on the toe-strike section S_{1->2}, its Jacobian A(xi) and sensitivity."""

"""Virtual-constraint controllers: phasing variable, desired evolution, xi packing, Gamma_i."""

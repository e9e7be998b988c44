"""The ntv command line (equilibrium, sim, forces, compare, gap diagnosis, replay, record, rollover, bench) and the bag recorder and player nodes."""

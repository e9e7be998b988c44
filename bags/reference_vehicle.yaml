# The "reference vehicle" of the slalom test set: the nominal IPM model of seed 000 plus
# two effects that the model leaves out (the suspects the paper names first, section VI),
# measured through the full sensor chain of data/ipm.yaml `sensors` (noise, bias, quantisation,
# orientation error). Effect names, units and ranges: ntv_sim/effects.py.
effects:
  - name: road_roughness          # an ISO 8608 class B road (Gd(n0) = 64e-6 m^3), the same
    # stretch of road under every run; left/right coherence 0.5 (assumed: a middle value)
    params: {gd_n0_m3: 64.0e-6, track_coherence: 0.5, seed: 2008}
  - name: joint_friction          # Coulomb friction in the suspension struts and links
    params: {strut_coulomb_n: 120.0}

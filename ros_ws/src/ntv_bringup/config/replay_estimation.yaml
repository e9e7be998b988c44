# Estimation on a replayed bag (replay_estimation.launch.py): the bag's time is the
# graph's time (ntv replay --clock), for every node of the launch.
/**:
  ros__parameters:
    use_sim_time: true

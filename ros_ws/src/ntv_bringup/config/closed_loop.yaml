# The closed tilt loop (closed_loop.launch.py): only values that differ from the nodes'
# defaults. Values every node shares go under /** (the launch file also sets
# use_sim_time and vehicle_file for all its nodes); nothing here is keyed by a node's
# name unless it is that node's alone, so a launch file's /** overrides still apply;
# a node is named /**/<name>, so the file holds in any namespace.
/**/sim_node:
  ros__parameters:
    # step to sample k+1 only with the command of sample k: the loop's result does not
    # depend on the machine's load (notes/control.md)
    lockstep: true
/**/tilt_controller_node:
  ros__parameters:
    # answer sample k with the inputs of sample k (wall wait, s), as the offline loop
    input_sync_s: 0.1

# Which bag/MCAP topics become the state and the actions:
#   actsync audit my_bag/ --config config/topics.example.yaml
#   actsync convert my_bag/ -o demos.hdf5 --repair --config config/topics.example.yaml
# --state-topic / --action-topic override `state` / `action` (both accept TOPIC or TOPIC:FIELD;
# --state-topic also takes several topics separated by commas).
# Every key is optional; without `state`/`action` the topics are picked by message type when
# that is unambiguous (PoseStamped, else JointState, else Odometry, else Float64MultiArray for
# the state; TwistStamped or JointTrajectory, else Twist, else Float64MultiArray for the
# commands; a bag whose only state is one control_msgs JointTrajectoryControllerState topic
# takes its feedback as the state and its reference as the commands).
# Other state streams: nav_msgs/Odometry (position | orientation | pose | twist), a TF chain
# (topic: /tf, field: BASE->TIP, or BASE->TIP:pose; /tf_static is read too), a controller
# state (field: feedback; its `reference` field as the action).
bags:
  state:                          # one or more state streams, resampled onto the command grid
    - topic: /arm/eef_pose        # geometry_msgs/PoseStamped: position | orientation | pose
      field: position
      key: robot0_eef_pos         # feature name in the corpus and the HDF5 obs/ group
    - topic: /arm/joint_states    # sensor_msgs/JointState: position | velocity | effort
      field: position
      key: robot0_joint_pos
  action:                         # the command stream; its median interval is the period
    topic: /arm/cmd               # TwistStamped: linear+angular | linear | angular
    field: linear+angular         # Float64MultiArray: data; JointState: position_or_velocity |
                                  # position | velocity; JointTrajectory (every point at
                                  # stamp + time_from_start): positions | velocities |
                                  # accelerations; Twist (unstamped: log time): as above
  gripper:                        # optional separate gripper command, appended to the action
    topic: /arm/gripper_cmd       # std_msgs/Float64 or any command type above
  sim_state_topic: null           # Float64MultiArray of the flattened MuJoCo state -> `states`
  episode_topic: null             # optional marker topic: each message starts a new episode
  gap_s: 0.5                      # a command silence longer than this ends an episode
  block_steps: 200                # one continuous run longer than 3x this is cut into blocks
  min_steps: 20                   # shorter episodes are dropped (counted in the report)
  block_s: 5.0                    # blocks last at least this long (matters above ~40 Hz)
  min_s: 1.0                      # episodes shorter than this are dropped too (high rates)
  use_log_time: false             # true: ignore header stamps, use the bag's log (receive) time
  fixed_blocks: false             # true: cut every run into block_steps blocks, the remainder
                                  # joining the last (the live monitor's window does this)
  session: null                   # session name of this bag (default: the bag's name)
  subframe_n: 10                  # state at least 2x the command rate: also re-gridded at
                                  # j/subframe_n of a period (sub-frame latency); 1: off
  subframe_max_rows: 400000       # no finer grid above this many rows (bounded memory)

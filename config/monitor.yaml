# Parameters of the actsync live monitor (node actsync_monitor).
#   ros2 run actsync_ros monitor --ros-args --params-file config/monitor.yaml
#   actsync monitor --ros-args --params-file config/monitor.yaml
# A session is one state topic and one command topic; list the sessions by name and configure
# each with dotted parameters. Unknown or malformed parameters stop the node at start.
actsync_monitor:
  ros__parameters:
    sessions: ["arm"]
    arm.state_topic: /arm/eef_pose
    arm.state_type: geometry_msgs/msg/PoseStamped     # or sensor_msgs/msg/JointState, std_msgs/msg/Float64MultiArray
    arm.command_topic: /arm/cmd
    arm.command_type: geometry_msgs/msg/TwistStamped  # or std_msgs/msg/Float64MultiArray, sensor_msgs/msg/JointState
    arm.control_period_s: 0.05                        # 0 = infer from the command stream
    # a tool pose only in TF: arm.state_topic: /tf:base_link->tool0 (:orientation, :pose) with
    # arm.state_type: tf2_msgs/msg/TFMessage (/tf and /tf_static composed); a ros2_control
    # controller alone: state_topic and command_topic both /arm_controller/controller_state,
    # types control_msgs/msg/JointTrajectoryControllerState (feedback vs reference)
    # optional per session:
    # arm.state_field: position      # PoseStamped: position | pose; JointState: position | velocity | effort
    # arm.command_field: twist       # TwistStamped: twist | linear; JointState: position | velocity | effort
    # arm.state_qos: sensor_data     # sensor_data (best effort) | reliable
    # arm.command_qos: reliable      # reliable | sensor_data (for best-effort publishers)
    # arm.robot: ""                  # sessions naming the same robot must agree, else ERROR
    # arm.action_model: auto         # auto | delta | target (absolute position targets, e.g. JointState)
    # arm.expected_shift_s: .nan     # target commands: the robot's known offset (s); decisions relative to it
    window_s: 30.0                   # sliding window audited per session, seconds (the change
                                     # detector's defaults were measured at 30 s: docs/monitor.md)
    audit_period_s: 2.0              # how often the window is audited (wall clock)
    max_shift: 10                    # shifts searched: -max_shift..max_shift control steps
    tau: 0.10                        # confidence needed for a confident verdict
    # further settings (defaults shown):
    # estimator: ridge               # core estimator: ridge | insample | correlation | vote | random
    # block_steps: 0                 # steps per pseudo-episode of the held-out split; 0 = auto
    # min_blocks: 4                  # blocks needed before the first audit
    # stale_after_s: 0.0             # silence before STALE; 0 = max(5 s, 3 audit periods)
    # seed: 0                        # seed of the held-out block split
    # n_splits: 3                    # held-out block splits averaged per audit (1 = one fit per
                                     # shift, cheaper; docs/monitor.md)
    # change_drift: 0.2              # CUSUM: evidence per audit an alternative shift must beat
    # change_threshold: 5.0          # CUSUM: accumulated evidence that confirms a change (ERROR)
    # change_settle_s: 0.0           # full windows pooled before the shift is final; 0 = window_s
    # change_hold_s: 0.0             # a shift change stays ERROR this long; 0 = window_s
    # evidence_horizon_s: 120.0      # the level weighs the audits' score curves over this much
                                     # stream time (exponentially; docs/monitor.md)
    # evidence_tau: 0.40             # how much better than alignment the accumulated shift must fit
    # min_evidence_s: 0.0            # seconds of motion before a shift may be WARN; 0 = 0.9 window_s
    # rate_tolerance: 0.25           # a command rate this far from 1/control_period_s is WARN
    # backjump_s: 0.5                # a stamp this far back (bag loop, sim time) resets the window
    # max_rate_hz: 1000.0            # highest message rate buffered in full (sizes the buffers)
    # qos_depth: 1000                # subscription queue depth (1 s of a 1 kHz stream)
    # audit_worker: true             # audit in a worker process (false: in the node's audit thread)
    # subframe_n: 1                  # 10: state >= 2x the command rate is also searched on a
                                     # 0.1-frame grid (each audit costs about 10 fits)

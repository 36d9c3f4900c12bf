# diagnostic_aggregator analyzers for the actsync live monitor: every "actsync: <session>"
# status on /diagnostics is grouped under one path, /Robot/actsync, in /diagnostics_agg (the
# tree rqt_robot_monitor shows). A session with no status for `timeout` seconds goes STALE
# there even if the monitor itself has stopped. See docs/dashboard.md.
#
#   ros2 run diagnostic_aggregator aggregator_node --ros-args \
#       --params-file config/diagnostic_aggregator.yaml
#   ros2 run rqt_robot_monitor rqt_robot_monitor
#
# Add the `actsync` block to your robot's own analyzers file to keep one aggregator.
analyzers:
  ros__parameters:
    path: Robot
    actsync:
      type: diagnostic_aggregator/GenericAnalyzer
      path: actsync
      startswith: ["actsync: "]   # the monitor names each status "actsync: <session>"
      timeout: 10.0               # seconds; the monitor publishes every audit_period_s (2 s)
      discard_stale: false        # keep showing a silent session, as STALE

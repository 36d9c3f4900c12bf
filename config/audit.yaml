# actsync audit settings: `actsync audit --config config/audit.yaml`.
# These are the defaults (actsync_ros.core.config.AuditConfig); a test keeps them equal.
audit:
  max_shift: 10             # search repair shifts r in [-10, 10] frames when the period is unknown
  estimator: ridge          # ridge | insample | correlation | vote | random
  seed: 0                   # seed of the demo-level split
  alpha: 0.01               # ridge penalty on standardised actions
  huber_delta: 1.0          # Huber delta on standardised state changes
  motion_percentile: 60.0   # keep steps at or above this motion percentile
  train_frac: 0.7           # demo-level train share
  n_splits: 1               # average the held-out score over this many seeded splits
  action_lags: 0            # extra covariates: earlier actions
  state_covariate: false    # extra covariate: the current state
  velocity_covariate: true  # extra covariate: the previous state change (the robot's momentum)
  ensemble: true            # with covariates: average with the actions-only model's curve
  tau: 0.10                 # confidence needed to inspect or repair
  abstain_confidence: 0.05  # below this, abstain
  min_episodes: 2           # fewer episodes: abstain
  min_pairs: 50             # fewer usable high-motion steps: abstain
  min_coupling: 0.05        # held-out gain over an action-blind model, else abstain
  low_data_episodes: 20     # fewer episodes: warn, never inspect or repair
  repair_min_episodes: 100  # fewer episodes: inspect instead of repair
  action_model: auto        # auto | delta | target (absolute position targets, e.g. LeRobot)
  max_shift_s: 0.5          # search range in seconds when the period is known (max_shift overrides)
  max_shift_cap_s: 2.0      # widen it up to this (estimate on the edge, or weak coupling); null: fixed
  expected_shift: null      # target data: declared offset in frames (decisions relative to it)
  expected_shift_s: null    # ... or in seconds
  channels: null            # "arm=0-5:robot0_eef_pos;gripper=6:robot0_gripper_qpos": groups of
                            # action dims audited apart (null: the reader's, or from dim names)
  gripper_alpha: 0.01       # gripper channels' state-conditioned model: ridge penalty per step
  gripper_huber_delta: 0.3  # ... and its Huber delta

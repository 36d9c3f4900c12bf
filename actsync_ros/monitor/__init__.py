"""The live monitor's logic, without rclpy: parameters, buffers, windows, sessions, change
detection and the audit worker. ``ros/`` wraps it in a node; ``eval/`` replays streams into it.
"""
from .change import ShiftChangeDetector, Step, evidence
from .config import (AUDIT_PARAMETERS, GLOBAL_DEFAULTS, SESSION_DEFAULTS, MonitorConfig,
                     SessionConfig, parse_parameters)
from .session import (ERROR, LEVEL_NAMES, OK, STALE, WARN, AuditJob, AuditOutcome, Counters,
                      SessionMonitor, SessionResult, cross_check, describe, run_audit)

__all__ = ["ShiftChangeDetector", "Step", "evidence", "AUDIT_PARAMETERS", "GLOBAL_DEFAULTS",
           "SESSION_DEFAULTS", "MonitorConfig", "SessionConfig", "parse_parameters", "ERROR",
           "LEVEL_NAMES", "OK", "STALE", "WARN", "AuditJob", "AuditOutcome", "Counters",
           "SessionMonitor", "SessionResult", "cross_check", "describe", "run_audit"]

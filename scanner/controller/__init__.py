"""The scan controller: state machine and the station that runs it."""
from scanner.controller.machine import (BUSY, STATES, ScanController, ScanFailure, ScanRequest,
                                        StatusSink, Timeouts, Work)

__all__ = ["BUSY", "STATES", "ScanController", "ScanFailure", "ScanRequest", "StatusSink",
           "Timeouts", "Work"]

"""What the operator reads: each NC fault code and controller state in plain words, with what to do."""
from __future__ import annotations

__all__ = ["STATE_WORDS", "FAULT_WORDS", "fault_words"]

STATE_WORDS = {
    "idle": "Ready. The NC starts the next scan.",
    "homing": "Finding the axis' home position.",
    "scanning": "Scanning: the tool turns step by step under the laser.",
    "analysing": "Measuring the tool from the scan.",
    "publishing": "Sending the result to the NC.",
    "done": "Finished. The NC takes the result over.",
    "fault": "Stopped by a fault.",
    "aborted": "Stopped: the scan was aborted.",
}

# fault enum name (profiles/nc/registers.toml) -> (what happened, what to do)
FAULT_WORDS = {
    "internal": ("The scanner software failed.", "Reset on the NC and scan again; if it repeats, call service "
                                                 "(the log on the service pages says why)."),
    "axis": ("The rotary axis stopped with a fault (drive, cable or homing).",
             "Check the tool is clamped and nothing blocks the spindle, then reset and scan again."),
    "head": ("The scanner head does not answer.", "Check the head cable; reset and scan again. If it repeats, "
                                                  "call service."),
    "camera": ("Too many camera pictures were missing.", "Check the head's cameras are clean and connected; "
                                                         "scan again."),
    "interlock": ("The head's safety interlock is open: the laser stayed off.",
                  "Close the guard door, then reset and scan again."),
    "analysis": ("The scan could not be measured.", "Scan again; if it repeats, call service."),
    "timeout": ("A step took far longer than it may.", "Reset and scan again; if it repeats, call service."),
    "profile": ("The tool family the NC selected is missing or wrong.",
                "Check the profile number in the NC program; service checks the family profile."),
    "publish": ("The result does not fit the NC's registers.", "Call service."),
    "untrusted": ("The scan cannot be trusted (reflections, dirt, coolant, or not this family's tool).",
                  "Clean and dry the tool, then scan again. If it repeats, call service."),
    "disk": ("The scanner's data disk is full: the scan was stopped or not started.",
             "Call service to free space (old recordings); then reset and scan again."),
}


def fault_words(name: str | None) -> tuple[str, str]:
    return FAULT_WORDS.get(name or "", ("Unknown fault.", "Reset on the NC; if it repeats, call service."))

"""Flight log: the MCAP recorder the runner writes through, and the reader the report uses."""

from groundstation.flightlog.reader import FlightLog, FlightLogError, read_flight
from groundstation.flightlog.recorder import FlightMetadata, FlightRecorder, RecorderError, log_path

__all__ = [
    "FlightLog",
    "FlightLogError",
    "FlightMetadata",
    "FlightRecorder",
    "RecorderError",
    "log_path",
    "read_flight",
]

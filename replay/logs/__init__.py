"""Drive logs: format v1, reader, writer, decoders, ROS 2 / Foxglove adapters, validation, CSV import.

The public reading API::

    from replay.logs import read_drive, read_drive_details, validate_log, Drive, DriveLogWriter

Modules inside this package import each other by module (``replay.logs.reader``), never
through this ``__init__``, so importing it creates no cycle.
"""

from replay.logs.drive import Drive
from replay.logs.reader import read_drive, read_drive_details
from replay.logs.validate import validate_log
from replay.logs.writer import DriveLogWriter

__all__ = ["Drive", "DriveLogWriter", "read_drive", "read_drive_details", "validate_log"]

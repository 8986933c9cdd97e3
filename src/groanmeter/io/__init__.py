"""Recordings in: the Recording abstraction, readers and writers (docs/format.md)."""

from groanmeter.io.readers import open_recording, register_reader
from groanmeter.io.recording import ArrayRecording, Channel, Recording

__all__ = ["ArrayRecording", "Channel", "Recording", "open_recording", "register_reader"]

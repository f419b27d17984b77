"""Recording demonstrations into LeRobot v3 datasets: writer, recorder thread, check, replay."""

from server.recording.dataset import CommittedEpisode, Dataset, DatasetMismatch
from server.recording.features import VideoOptions, build_features
from server.recording.recorder import Recorder, RecordingError

__all__ = [
    "CommittedEpisode",
    "Dataset",
    "DatasetMismatch",
    "Recorder",
    "RecordingError",
    "VideoOptions",
    "build_features",
]

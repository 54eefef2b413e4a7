"""Python client of the RatSLAM map server (docs/server.md; client/python/README.md)."""

from ratslam.client import Client, Graph, MapWatch, folder_frames, frame, image
from ratslam.errors import (AlreadyExists, InvalidArgument, NotFound, RatslamError, ResourceExhausted,
                            Unauthenticated, Unavailable)
from ratslam.v1 import options_pb2, slam_pb2

__all__ = [
    "AlreadyExists", "Client", "Graph", "InvalidArgument", "MapWatch", "NotFound", "RatslamError", "ResourceExhausted",
    "Unauthenticated", "Unavailable", "folder_frames", "frame", "image", "options_pb2", "slam_pb2",
]

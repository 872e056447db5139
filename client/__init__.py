"""Python client for the grasp-detection service: frames in, typed 5D grasps out, over HTTP.

Depends only on numpy, httpx and OpenCV, so it can be installed on a robot without the rest.
"""

from client.camera import Intrinsics, parse_intrinsics
from client.errors import (
    BadRequestError,
    GraspClientError,
    GraspServiceError,
    InvalidInputError,
    PayloadTooLargeError,
    ResponseFormatError,
    ServiceUnavailableError,
    UnauthorizedError,
    UnsupportedMediaError,
)
from client.grasp_client import AsyncGraspClient, GraspClient, ServiceUnreachableError
from client.result import CameraPoint, Grasp, GraspResult, ModelInfo, PixelGrasp, RobotGrasp, Timing
from client.retry import RetryPolicy

__all__ = [
    "AsyncGraspClient",
    "BadRequestError",
    "CameraPoint",
    "Grasp",
    "GraspClient",
    "GraspClientError",
    "GraspResult",
    "GraspServiceError",
    "Intrinsics",
    "InvalidInputError",
    "ModelInfo",
    "PayloadTooLargeError",
    "PixelGrasp",
    "ResponseFormatError",
    "RetryPolicy",
    "RobotGrasp",
    "ServiceUnavailableError",
    "ServiceUnreachableError",
    "Timing",
    "UnauthorizedError",
    "UnsupportedMediaError",
    "parse_intrinsics",
]

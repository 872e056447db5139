"""Locust scenario: robots posting real frames to POST /grasp over the multipart fast path.

Run through `python -m bench locust` (headless, bounded). Frames come from BENCH_DATA (a dataset folder) when
set, else synthetic frames (`bench.frames`), BENCH_FRAMES of them. A 503 is load shedding working as designed:
it is recorded under its own name ("POST /grasp shed 503") as a success, and the user waits Retry-After as a
well-behaved robot client would, so shedding shows up as a rate, not as failures.
"""
from __future__ import annotations

import os
from pathlib import Path

import gevent
from locust import FastHttpUser, between, task

from bench.frames import load_frames

FRAMES, _ = load_frames(Path(os.environ["BENCH_DATA"]) if os.environ.get("BENCH_DATA") else None,
                        int(os.environ.get("BENCH_FRAMES", "8")), int(os.environ.get("BENCH_SEED", "0")))
BODIES = [frame.multipart() for frame in FRAMES]


class Robot(FastHttpUser):
    wait_time = between(0.0, 0.05)

    def on_start(self) -> None:
        self.index = id(self) % len(BODIES)

    @task
    def grasp(self) -> None:
        body, content_type = BODIES[self.index % len(BODIES)]
        self.index += 1
        retry_after_s = 0.0
        with self.client.post("/grasp", data=body, headers={"Content-Type": content_type}, name="POST /grasp",
                              catch_response=True) as response:
            if response.status_code == 503:
                response.request_meta["name"] = "POST /grasp shed 503"
                response.success()
                retry_after_s = float(response.headers.get("Retry-After") or 1.0)
            elif response.status_code != 200:
                response.failure(f"status {response.status_code}")
        if retry_after_s:
            gevent.sleep(retry_after_s)

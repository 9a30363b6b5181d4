"""Videos of an evaluation episode: the screens with the running score drawn in a strip under
each, as a GIF and as an MP4 (MPEG-4 Part 2, written by OpenCV, already a dependency), one image
per agent step (4 emulator frames at 60 Hz: 15 images per second is real time)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

VIDEO_FPS = 15  # one image per agent step of 4 frames at 60 Hz: real time
VIDEO_SCALE = 2  # the MP4's pixels per screen pixel (the GIF keeps the screen's size)


class ScoredScreens(list):
    """The screens run_episode appends (one before each step), with the score at each."""

    def __init__(self, env: Any) -> None:
        super().__init__()
        self.env = env
        self.scores: list[float] = []

    def append(self, screen: np.ndarray) -> None:
        super().append(screen)
        self.scores.append(float(self.env.episode_return))


def annotate(screen: np.ndarray, score: float, label: str, scale: int = 1) -> np.ndarray:
    """The screen (H x W x 3, RGB) scaled up `scale` times, over a strip with the score."""
    import cv2

    image = np.repeat(np.repeat(screen, scale, axis=0), scale, axis=1) if scale > 1 else screen
    height, width = image.shape[:2]
    strip = 16 * scale
    out = np.zeros((height + strip, width, 3), dtype=np.uint8)
    out[:height] = image
    font, size = cv2.FONT_HERSHEY_SIMPLEX, 0.35 * scale
    baseline = height + strip - 5 * scale
    cv2.putText(out, f"score {score:g}", (3 * scale, baseline), font, size, (255, 255, 255))
    (text_w, _), _ = cv2.getTextSize(label, font, size, 1)
    cv2.putText(out, label, (width - text_w - 3 * scale, baseline), font, size, (160, 160, 160))
    return out


def write_videos(stem: Path, screens: list[np.ndarray], scores: list[float], label: str) -> None:
    """<stem>.gif and <stem>.mp4 of the screens, the running score under each; atomically."""
    import cv2
    from PIL import Image

    gif, mp4 = stem.with_suffix(".gif"), stem.with_suffix(".mp4")
    frames = [Image.fromarray(annotate(s, r, label)) for s, r in zip(screens, scores, strict=True)]
    tmp = gif.with_suffix(".tmp.gif")
    # one image per agent step (4 emulator frames at 60 Hz): 15 images per second is real time
    frames[0].save(tmp, save_all=True, append_images=frames[1:], duration=67, loop=0)
    os.replace(tmp, gif)

    first = annotate(screens[0], scores[0], label, VIDEO_SCALE)
    tmp = mp4.with_suffix(".tmp.mp4")
    size = (first.shape[1], first.shape[0])
    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), VIDEO_FPS, size)
    if not writer.isOpened():
        raise RuntimeError(f"OpenCV cannot write {mp4} (no MPEG-4 encoder in this build)")
    try:
        for screen, score in zip(screens, scores, strict=True):
            image = annotate(screen, score, label, VIDEO_SCALE)
            writer.write(cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    finally:
        writer.release()
    os.replace(tmp, mp4)

"""Videos of an evaluation episode, for any kind: the images with the running score drawn in a
strip under each, as an MP4 that browsers play (H.264 in yuv420p, written by PyAV, whose wheel
carries FFmpeg with libx264) and, for small images, a GIF. One image per agent step; the kind
says how many steps make a second of real time (Atari: 15, four 60 Hz frames a step)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from es_atari.core import atomic

MP4_SCALE_BELOW = 320  # images narrower than this are scaled up (Atari's 160) in the MP4
GIF_MAX_WIDTH = 320  # a GIF of larger images (MuJoCo's renders) would be tens of MB: MP4 only
MP4_CRF = 23  # libx264's default quality
MP4_PRESET = "veryfast"  # far faster than "medium", the file a little larger (docs/performance.md)


class ScoredScreens(list):
    """The screens an episode loop appends (one before each step), with the score at each."""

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
    unit = max(scale, width // 160)  # the strip and its text grow with the image
    strip = 16 * unit
    out = np.zeros((height + strip, width, 3), dtype=np.uint8)
    out[:height] = image
    font, size = cv2.FONT_HERSHEY_SIMPLEX, 0.35 * unit
    baseline = height + strip - 5 * unit
    text = f"score {score:g}" if float(score).is_integer() else f"score {score:.1f}"
    cv2.putText(out, text, (3 * unit, baseline), font, size, (255, 255, 255))
    room = width - cv2.getTextSize(text, font, size, 1)[0][0] - 9 * unit  # right of the score
    small = size
    while cv2.getTextSize(label, font, small, 1)[0][0] > room and len(label) > 1:
        if small > 0.6 * size:  # smaller first, then shorter: never over the score
            small *= 0.9
        else:
            label = label.removesuffix("..")[:-1] + ".."
    (text_w, _), _ = cv2.getTextSize(label, font, small, 1)
    cv2.putText(out, label, (width - text_w - 3 * unit, baseline), font, small, (160, 160, 160))
    return out


def write_mp4(path: Path, images: Sequence[np.ndarray], fps: int) -> None:
    """An H.264 / yuv420p MP4 of RGB uint8 images of one size, moov atom first (a browser plays
    it while it loads); odd sizes padded to even ones (yuv420p halves both); atomically."""
    import av

    shape = images[0].shape
    for i, image in enumerate(images):  # the encoder would rescale a stray size silently
        if image.shape != shape or image.dtype != np.uint8 or len(shape) != 3 or shape[2] != 3:
            raise ValueError(
                f"image {i} is {image.dtype} {image.shape}; valid: uint8 of image 0's {shape}, RGB"
            )
    height, width = shape[:2]
    pad = ((0, height % 2), (0, width % 2), (0, 0))
    with (
        atomic.replaced(path) as tmp,
        av.open(str(tmp), mode="w", format="mp4", options={"movflags": "+faststart"}) as out,
    ):
        stream = out.add_stream("libx264", rate=int(fps))
        stream.width, stream.height = width + width % 2, height + height % 2
        stream.pix_fmt = "yuv420p"  # browsers play no other H.264 chroma layout
        stream.options = {"crf": str(MP4_CRF), "preset": MP4_PRESET}
        for image in images:
            frame = av.VideoFrame.from_ndarray(np.pad(image, pad, mode="edge"), format="rgb24")
            out.mux(stream.encode(frame))
        out.mux(stream.encode())  # the frames the encoder still holds


def write_videos(
    stem: Path, screens: list[np.ndarray], scores: list[float], label: str, fps: int
) -> list[str]:
    """<stem>.mp4 (and <stem>.gif for small images) of the screens, the running score under
    each, atomically; returns the file names written."""
    from PIL import Image

    width = screens[0].shape[1]
    scale = 2 if width < MP4_SCALE_BELOW else 1
    mp4 = stem.with_suffix(".mp4")
    write_mp4(
        mp4, [annotate(s, r, label, scale) for s, r in zip(screens, scores, strict=True)], fps
    )
    written = [mp4.name]
    if width <= GIF_MAX_WIDTH:
        gif = stem.with_suffix(".gif")
        frames = [
            Image.fromarray(annotate(s, r, label)) for s, r in zip(screens, scores, strict=True)
        ]
        with atomic.replaced(gif) as tmp:
            frames[0].save(
                tmp, format="GIF", save_all=True, append_images=frames[1:],
                duration=1000 // fps, loop=0,
            )  # fmt: skip
        written.insert(0, gif.name)
    return written

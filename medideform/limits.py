"""Limits and default sizes a user meets: frame sides, frame rates, frame counts, windows.

One home for each number, so the command line, the window, the recorder and the video writer
refuse the same things with the same bounds.
"""

from __future__ import annotations

#: Largest side of a video frame or an offscreen picture, in pixels (H.264's level limits, and
#: an 8192 x 8192 RGB frame is already 200 MB).
MAX_FRAME_SIDE = 8192
#: Smallest side of an offscreen picture, in pixels.
MIN_FRAME_SIDE = 16
#: Frame sides the recorder offers are multiples of this (H.264 macroblocks; imageio would
#: resize otherwise).
FRAME_SIDE_STEP = 16
#: Frame size of a video when none is given, in pixels (width, height).
DEFAULT_FRAME_SIZE = (1280, 720)
#: Highest frame rate a video may play at (frames per second).
MAX_FPS = 240
#: Frame rate of a video when none is given (frames per second).
DEFAULT_FPS = 30
#: Most frames one animation may sample (memory and time stay bounded).
MAX_FRAMES = 100_000
#: Smallest and largest window side in pixels (a 100000-pixel side made the GL surface crash).
MIN_WINDOW_SIDE = 200
MAX_WINDOW_SIDE = 8192

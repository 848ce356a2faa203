"""The overlay draws each track where it is, in its id's colour, coasting ones thinner, with the status band."""
from types import SimpleNamespace

import numpy as np

from cadenet_visualization.overlay import (box_corners, draw_overlay, id_colour, live_status, RecentFrames,
                                           track_label)


def track(track_id=7, box=(100, 120, 220, 200), coasting=False, updated_by=1):
    return SimpleNamespace(id=track_id, class_name="car", confidence=0.8, updated_by=updated_by,
                           time_since_update=0.2 if coasting else 0.0,
                           x_min=box[0], y_min=box[1], x_max=box[2], y_max=box[3])


def near(pixel, colour, tolerance=60) -> bool:
    """Return whether a pixel is the colour, give or take anti-aliasing."""
    return int(np.abs(np.asarray(pixel, int) - colour).max()) <= tolerance


def outline_width(image, row, column, colour) -> int:
    """Return how many px around ``column`` on ``row`` have the outline's colour."""
    return sum(near(image[row, c], colour) for c in range(column - 4, column + 5))


def test_tracks_are_drawn_in_their_id_colour_at_their_box_and_nothing_else_moves():
    frame = np.full((360, 640, 3), 90, np.uint8)
    live, coasting = track(7), track(8, (400, 150, 500, 300), coasting=True, updated_by=0)
    out = draw_overlay(frame, [live, coasting], status=live_status(2, "fog", 3.0, 0.35, 1.0))
    assert out.shape == frame.shape and (frame == 90).all(), "the frame itself is not drawn on"
    mid = (120 + 200) // 2
    assert near(out[mid, 100], id_colour(7)) and near(out[mid, 220], id_colour(7))
    assert near(out[225, 400], id_colour(8)) and near(out[225, 500], id_colour(8))
    # an updated track's outline is twice a coasting one's (at 640 px wide: 2 px against 1)
    assert outline_width(out, mid, 100, id_colour(7)) > outline_width(out, 225, 400, id_colour(8)) >= 1
    assert (out[250:300, 300:350] == 90).all(), "away from boxes and text the frame is unchanged"
    assert out[:10].mean() < 90, "the status band darkens the top"
    assert id_colour(7) != id_colour(8)


def test_labels_status_corners_and_recent_frames():
    assert track_label(track(3, updated_by=3)) == "#3 car 0.80 S+Q"
    assert track_label(track(3, coasting=True, updated_by=0)).endswith(" coasting")
    status = live_status(4, "snow", 2.4, 0.31, 0.5)
    assert status[0] == "tracks 4  weather snow (2 s ago)  quality lag 310 ms (0 s ago)"
    assert live_status(0, None, None, None, None)[0] == "tracks 0  weather -  quality lag -"
    assert box_corners(track(box=(1, 2, 3, 4))) == [(1, 2), (3, 2), (3, 4), (1, 4)]
    frames = RecentFrames(2)
    for stamp in (10, 20, 30):
        frames.add(stamp, f"frame {stamp}")
    assert frames.get(10) is None and frames.get(30) == "frame 30" and len(frames) == 2

"""Tiles and the fusion of the safety detections with the quality views (ROS-free, numpy in, numbers out)."""
from dataclasses import replace

import numpy as np
import pytest

from cadenet_common.detections import Detections, STREAM_FUSED, STREAM_QUALITY, STREAM_SAFETY
from cadenet_quality.fusion import fuse, FusionConfig, nms_union, pool_views, View, weighted_box_fusion
from cadenet_quality.pee import reliability_map
from cadenet_quality.tiles import cut_by_tile_edge, inside, tile_grid, to_frame


# equal weights, no per-scale factor, every safety box kept: the arithmetic of the tests stays plain
PLAIN = FusionConfig(weight_safety=1.0, small_object_px=0.0, safety_min_score=0.0, containment=0.8)


def dets(boxes, scores, classes):
    return Detections(np.array(boxes, np.float32).reshape(-1, 4), np.array(scores, np.float32),
                      np.array(classes, np.int32))


def test_tile_grid_covers_the_frame_with_overlap_and_knows_its_inner_edges():
    tiles = tile_grid(1000, 600, 2, 2, 0.6)
    assert len(tiles) == 4
    assert (tiles[0].x0, tiles[0].y0, tiles[0].x1, tiles[0].y1) == (0, 0, 600, 360)
    assert (tiles[3].x0, tiles[3].y0, tiles[3].x1, tiles[3].y1) == (400, 240, 1000, 600)
    assert tiles[0].inner == (False, False, True, True) and tiles[3].inner == (True, True, False, False)
    band = tile_grid(1000, 600, 1, 2, 0.5)  # one row: centred on the horizon
    assert [(t.y0, t.y1) for t in band] == [(150, 450), (150, 450)] and all(t.inner[1] and t.inner[3] for t in band)
    assert tile_grid(1000, 600, 0, 2, 0.6) == []
    with pytest.raises(ValueError):
        tile_grid(1000, 600, 2, 2, 0.0)
    image = np.arange(600 * 1000 * 3, dtype=np.uint32).reshape(600, 1000, 3).astype(np.uint8)
    crop = tiles[3].crop(image)
    assert crop.shape == (360, 600, 3) and crop.flags.c_contiguous
    np.testing.assert_array_equal(crop, image[240:, 400:])


def test_tile_boxes_map_back_and_cut_ones_are_flagged():
    tile = tile_grid(1000, 600, 2, 2, 0.6)[0]  # inner edges: right (x = 600) and bottom (y = 360)
    local = dets([[10, 10, 50, 50], [560, 100, 599, 140], [100, 330, 140, 360]], [0.9, 0.8, 0.7], [2, 2, 2])
    frame = to_frame(local, tile)
    np.testing.assert_array_equal(frame.boxes, local.boxes)  # the top-left tile starts at the origin
    assert cut_by_tile_edge(frame.boxes, tile, 2.0).tolist() == [False, True, True]
    moved = to_frame(local, tile_grid(1000, 600, 2, 2, 0.6)[3])
    np.testing.assert_array_equal(moved.boxes[0], [410, 250, 450, 290])
    assert inside(np.array([[410, 250, 450, 290]]), np.array([400, 240, 1000, 600])).tolist() == [True]


def test_wbf_agreement_raises_a_box_a_lone_look_lowers_it():
    safety = dets([[100, 100, 200, 200]], [0.8], [2])
    enhanced = View("enhanced", dets([[102, 98, 204, 202], [400, 100, 440, 140]], [0.7, 0.3], [2, 2]))
    config = replace(PLAIN, quality_min_score=0.2)
    fused = weighted_box_fusion(safety, [enhanced], config)
    # the car both saw: one fused box, between the two, scored by both; the lone quality box: 0.3 / 2 < 0.2
    assert len(fused) == 1 and fused.streams[0] == STREAM_FUSED
    assert fused.scores[0] == pytest.approx(0.75)
    assert 100 < fused.boxes[0, 0] < 102 and 200 < fused.boxes[0, 2] < 204
    lower = weighted_box_fusion(safety, [enhanced], replace(config, quality_min_score=0.1))
    assert len(lower) == 2 and STREAM_QUALITY in lower.streams


def test_wbf_republishes_a_safety_box_without_quality_evidence_unchanged():
    safety = dets([[100, 100, 200, 200], [300, 300, 340, 360]], [0.8, 0.4], [2, 0])
    enhanced = View("enhanced", dets([[101, 100, 200, 201]], [0.9], [2]))
    fused = weighted_box_fusion(safety, [enhanced], PLAIN)
    alone = fused.select(fused.streams == STREAM_SAFETY)
    np.testing.assert_array_equal(alone.boxes, [[300, 300, 340, 360]])
    assert alone.scores.tolist() == pytest.approx([0.4]) and alone.class_ids.tolist() == [0]
    # an unconfirmed safety box below safety_min_score (its fused score 0.4 / 2) is dropped
    strict = weighted_box_fusion(safety, [enhanced], replace(PLAIN, safety_min_score=0.25))
    assert STREAM_SAFETY not in strict.streams and len(strict) == 1


def test_wbf_classes_never_merge_and_a_view_gives_one_box_per_cluster():
    safety = dets([[100, 100, 200, 200]], [0.8], [2])
    enhanced = View("enhanced", dets([[100, 100, 200, 200], [100, 100, 200, 200]], [0.7, 0.6], [7, 2]))
    fused = weighted_box_fusion(safety, [enhanced], replace(PLAIN, quality_min_score=0.3))
    assert sorted(fused.class_ids.tolist()) == [2, 7]


def test_wbf_drops_cut_tile_boxes_and_parts_inside_a_full_frame_box():
    safety = dets([[100, 100, 400, 300]], [0.9], [7])  # a truck the full frame saw
    tile = tile_grid(1000, 600, 2, 2, 0.6)[0]
    part = dets([[150, 150, 250, 250], [560, 100, 599, 140]], [0.9, 0.9], [2, 2])  # a "car" inside it; a cut box
    view = View("tile0", part, region=tile.box, cut=cut_by_tile_edge(part.boxes, tile, 2.0))
    enhanced = View("enhanced", dets([[100, 100, 400, 300]], [0.8], [7]))
    fused = weighted_box_fusion(safety, [enhanced, view], replace(PLAIN, quality_min_score=0.0))
    assert fused.class_ids.tolist() == [7]
    kept = weighted_box_fusion(safety, [enhanced, view], replace(PLAIN, quality_min_score=0.0, containment=1.0))
    assert sorted(kept.class_ids.tolist()) == [2, 7]  # containment off: the part stays; the cut box never


def test_small_objects_are_not_held_against_by_views_that_saw_them_too_small():
    small = [[500, 300, 512, 310]]  # 10 px tall: 5 px at the full frame's scale 0.5
    tile = View("tile0", dets(small, [0.5], [2]), region=np.array([300, 200, 900, 560], np.float32), scale=1.0)
    enhanced = View("enhanced", Detections.empty(), scale=0.5)
    plain = weighted_box_fusion(Detections.empty(), [enhanced, tile], replace(PLAIN, quality_min_score=0.0),
                                safety_scale=0.5)
    scaled = weighted_box_fusion(Detections.empty(), [enhanced, tile],
                                 replace(PLAIN, quality_min_score=0.0, small_object_px=20.0), safety_scale=0.5)
    assert plain.scores[0] == pytest.approx(0.5 / 3)  # safety and enhanced saw nothing there
    assert scaled.scores[0] > plain.scores[0]  # they saw it at 5 px of 20: they count a quarter each


def test_nms_union_keeps_safety_boxes_unchanged_and_egnms_keeps_their_scores():
    safety = dets([[100, 100, 200, 200]], [0.6], [2]).with_stream(STREAM_SAFETY)
    quality = dets([[102, 100, 200, 200], [400, 100, 440, 140]], [0.9, 0.3], [2, 2])
    union = nms_union(safety, quality, 0.5)
    assert len(union) == 2 and union.streams.tolist() == [STREAM_QUALITY, STREAM_QUALITY]
    frame = np.random.default_rng(0).integers(0, 255, (240, 480, 3), np.uint8)
    rmap = reliability_map(frame)
    views = [View("enhanced", quality)]
    config = FusionConfig(fusion="egnms", view_min_score=0.25)
    fused = fuse(safety, views, rmap, config, 0.45, 0.0)
    kept_safety = fused.select(fused.streams == STREAM_SAFETY)
    assert np.all(kept_safety.scores == pytest.approx(0.6)) or len(kept_safety) == 0
    alone = fuse(safety, views, rmap, FusionConfig(fusion="none", view_min_score=0.25), 0.45, 0.0)
    # the quality box where the safety car is stands for it (fused); the other is the quality stream's alone
    assert len(alone) == 2 and alone.streams.tolist() == [STREAM_FUSED, STREAM_QUALITY]
    union = fuse(safety, views, rmap, FusionConfig(fusion="nms", view_min_score=0.25), 0.5, 0.0)
    assert union.streams.tolist() == [STREAM_FUSED, STREAM_QUALITY]
    assert np.all(np.isfinite(alone.reliability))
    assert len(pool_views(views, 0.45, min_score=0.5)) == 1


def test_fusion_config_is_checked():
    with pytest.raises(ValueError, match="fusion"):
        FusionConfig(fusion="average")
    with pytest.raises(ValueError):
        FusionConfig(wbf_iou=1.5)


def test_two_tiles_packed_into_one_canvas_come_back_to_their_own_places():
    from cadenet_quality.tiles import pack_tiles, unpack

    image = np.random.default_rng(1).integers(0, 255, (600, 1000, 3), np.uint8)
    left, right = tile_grid(1000, 600, 2, 2, 0.6)[:2]  # the top row: 600x360 each, so stacked vertically
    canvas, placements = pack_tiles(image, [left, right])
    assert canvas.shape == (720, 600, 3)
    np.testing.assert_array_equal(canvas[:360], image[:360, :600])
    np.testing.assert_array_equal(canvas[360:], image[:360, 400:])
    assert placements[0].seams == (False, False, False, True) and placements[1].seams == (False, True, False, False)
    # one box in each tile, one across the seam (neither's), one cut by the first tile's inner right edge
    found = dets([[10, 10, 50, 50], [100, 400, 150, 450], [200, 340, 260, 380], [560, 100, 600, 140]],
                 [0.9, 0.8, 0.7, 0.6], [2, 2, 2, 2])
    first, first_cut = unpack(found, placements[0], 2.0)
    second, second_cut = unpack(found, placements[1], 2.0)
    kept_first, kept_second = first.boxes[~first_cut], second.boxes[~second_cut]
    np.testing.assert_array_equal(kept_first, [[10, 10, 50, 50]])
    np.testing.assert_array_equal(kept_second, [[500, 40, 550, 90]])  # canvas y 400 - 360, x + the tile's 400
    # the seam-crossing box belongs to the tile holding its centre (the second) and is cut there; the edge box
    # is cut in the first
    assert len(first) + len(second) == 4 and first_cut.sum() == 1 and second_cut.sum() == 1


def test_the_pipeline_packs_tiles_when_asked_and_needs_fewer_inferences():
    from cadenet_quality.node_parameters import node_values, pipeline_config
    from cadenet_quality.pipeline import QualityPipeline

    calls = []

    def detector(bgr):
        calls.append(bgr.shape)
        return Detections.empty()

    frame = np.random.default_rng(2).integers(0, 255, (360, 640, 3), np.uint8)
    for packing, inferences in ((1, 5), (2, 3)):
        calls.clear()
        config = pipeline_config(node_values(overrides={"tiles_per_inference": packing}))
        result = QualityPipeline(detector, config).process(frame, Detections.empty(), now=0.0)
        assert result.inferences == inferences == len(calls)
        assert len([v for v in result.views if v.name.startswith("tile")]) == 4

"""The virtual down camera's bare floor: a frame with no tag in its footprint is the frame the
renderer gives, holds nothing a decoder or the candidate search could find, and is skipped by the
robot's body but for a seeded sample on a stream of its own; every frame with a tag in it (cut by
the frame's edge, or smeared) is rendered and decoded. So a trial is the same with the skip and
without it: the same claims and poses."""

from __future__ import annotations

import csv
import json
import math
import sqlite3

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from host.field.trial import Trial, TrialOptions
from host.plan.layout import make_plan
from host.robot.body import RobotBody, RobotGeometry
from host.robot.camera import BareFloorFrame, SyntheticSource
from host.robot.render import floor_frame
from host.robot.tags import CANDIDATE_THRESHOLD, ZxingDetector, tag_candidates
from host.robot.virtual import BARE_DECODE_FRACTION, DOWN_LIGHTING, TAG_CM, DownView, World
from host.robot.virtual_firmware import Body


def _view(tags=None, seed=1, **kw) -> DownView:
    return DownView(World(dict(tags or {})), Body(), RobotGeometry(), np.random.default_rng(seed), **kw)


def _visible_over_every_tag(view: DownView) -> list:
    """DownView.visible as defined: every tag of the floor tested."""
    b, g = view.body, view.g
    h = math.radians(b.facing)
    cx, cy = b.x + g.down_offset_cm * math.sin(h), b.y + g.down_offset_cm * math.cos(h)
    out = []
    for tag_id, (tx, ty, angle) in view.world.tags.items():
        dx, dy = tx - cx, ty - cy
        forward, right = dx * math.sin(h) + dy * math.cos(h), dx * math.cos(h) - dy * math.sin(h)
        if abs(right) < view.half_w + TAG_CM * 0.6 and abs(forward) < view.half_h + TAG_CM * 0.6:
            out.append((tag_id, angle, right, forward, abs(right) < view.half_w - 1.5 and abs(forward) < view.half_h - 1.5))
    return out


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(0, 400), spread=st.sampled_from([20.0, 80.0, 400.0]))
def test_the_tags_a_look_tests_are_the_floors_near_it_in_the_floors_order(seed, n, spread):
    """The camera tests the tags binned near its patch, not the whole floor: for floors of any
    size and density and robots anywhere (on bins' edges too), the same tags in the same order
    as testing every tag."""
    g = np.random.default_rng(seed)
    tags = {int(i): (float(x), float(y), float(a)) for i, x, y, a in zip(
        g.permutation(10_000)[:n], g.uniform(-spread, spread, n).round(int(g.integers(0, 3))),
        g.uniform(-spread, spread, n), g.uniform(0, 360, n))}
    view = _view(tags)
    for _ in range(25):
        view.body.x, view.body.y = (float(v) for v in g.uniform(-spread, spread, 2).round(int(g.integers(0, 2))))
        view.body.heading = float(g.uniform(0, 360))
        assert list(view.visible()) == _visible_over_every_tag(view)
        if n:  # and right over a tag, so that some are in view
            tx, ty, _ = tags[next(iter(tags))]
            view.body.x, view.body.y = tx - 0.5, ty - view.g.down_offset_cm
            view.body.heading = 0.0
            assert list(view.visible()) == _visible_over_every_tag(view)


def test_a_bare_frame_is_the_renderers_frame_and_holds_nothing_to_read():
    detector = ZxingDetector()
    for seed in range(1, 6):
        view = _view(seed=seed)
        for n in range(1, 9):  # every texture twice
            frame = view.render()
            assert isinstance(frame, BareFloorFrame) and not frame.flags.writeable
            fresh = floor_frame([], np.random.default_rng(0), 640, 480, DOWN_LIGHTING, texture=view.textures[n % 4])
            assert np.array_equal(np.asarray(frame), fresh)
            # the floor stays below the paper's threshold: no square to align on, and no code
            assert fresh.max() < CANDIDATE_THRESHOLD and tag_candidates(fresh) == []
            assert detector.detect(fresh) == []


def test_a_frame_with_a_tag_in_view_is_rendered_for_the_decoder_whole_cut_or_smeared():
    g = RobotGeometry()
    half_w = 320 / g.down_px_per_cm
    whole = _view({7: (0.0, g.down_offset_cm, 0.0)})
    frame = whole.render()
    assert not isinstance(frame, BareFloorFrame)
    assert [t.tag_id for t in ZxingDetector().detect(frame)] == [7]
    cut = _view({7: (half_w + 0.6, g.down_offset_cm, 0.0)})  # its paper across the frame's edge
    assert [v[0] for v in cut.visible()] == [7] and not list(cut.in_patch())
    assert not isinstance(cut.render(), BareFloorFrame)

    class Smeared(DownView):
        def legible(self, *args):
            return False
    smeared = Smeared(World({7: (0.0, g.down_offset_cm, 0.0)}), Body(), g, np.random.default_rng(1))
    frame = smeared.render()
    assert not isinstance(frame, BareFloorFrame) and ZxingDetector().detect(frame) == []
    assert tag_candidates(frame)  # its paper shows: the alignment has a square to centre on


@pytest.mark.slow
def test_the_sample_decoded_is_seeded_on_its_own_stream_and_near_its_fraction():
    n = 3000
    sampled, every = _view(seed=4), _view(seed=4, decode_every_frame=True)
    decoded = sum(bool(sampled.render().decode) for _ in range(n))
    frames = [every.render() for _ in range(n)]
    assert all(isinstance(f, BareFloorFrame) and f.decode for f in frames)
    # the sample draws from its own stream only: the view's own generator is where the other's is
    assert sampled.rng.bit_generator.state == every.rng.bit_generator.state
    sd = math.sqrt(n * BARE_DECODE_FRACTION * (1 - BARE_DECODE_FRACTION))
    assert abs(decoded - n * BARE_DECODE_FRACTION) < 4 * sd
    assert (sampled.census.frames, sampled.census.bare) == (n, n)
    again = _view(seed=4)
    assert sum(bool(again.render().decode) for _ in range(n)) == decoded  # seeded


class _Counting:
    def __init__(self, answer=()):
        self.calls, self.answer = 0, list(answer)

    def detect(self, image):
        self.calls += 1
        return list(self.answer)


def _body(frame, detector) -> RobotBody:
    return RobotBody(link=None, down_camera=SyntheticSource(lambda: frame), front_camera=None,
                     tag_detector=detector, beacon_detector=None)


def test_the_body_skips_the_decoder_on_bare_floor_but_for_the_sampled_frames_whose_reads_are_counted():
    view = _view()
    frame = view._bare_frame(0, decode=False)
    detector = _Counting()
    body = _body(frame, detector)
    assert body.look_down() == [] and detector.calls == 0 and body._candidate() is None
    sampled = view._bare_frame(0, decode=True)
    false_read = _Counting(answer=["a code read on bare floor"])
    body = _body(sampled, false_read)
    assert body.look_down() == ["a code read on bare floor"] and false_read.calls == 1
    assert (view.census.bare_decoded, view.census.false_reads) == (1, 1)
    plain = _Counting()
    assert _body(np.asarray(sampled).copy(), plain).look_down() == [] and plain.calls == 1  # a real camera's


def _run(out, every: bool):
    trial = Trial(TrialOptions(robots=2, plan=make_plan("powerlaw", 3), seed=3, minutes=2.0, out=out,
                               progress=False, prediction_runs=2, decode_every_frame=every,
                               run_name="trial-3"))
    rec = trial.run()
    with (out / "export" / "poses.csv").open() as f:
        poses = [(r["robot"], r["seq"], r["tick"], r["x_m"], r["y_m"], r["heading_deg"], r["state"])
                 for r in csv.DictReader(f)]
    with sqlite3.connect(out / "nest.db") as conn:
        claims = conn.execute("SELECT tag, robot, tick, x, y FROM claims ORDER BY id").fetchall()
    return rec, poses, claims


@pytest.mark.slow
def test_a_trial_is_the_same_with_the_skip_and_without_it(tmp_path):
    skip, every = _run(tmp_path / "skip", False), _run(tmp_path / "every", True)
    assert skip[2] and skip[2] == every[2]  # claims: tag, robot, tick, where
    assert len(skip[1]) > 100 and skip[1] == every[1]  # poses
    cam_skip, cam_every = skip[0].pop("down_camera"), every[0].pop("down_camera")
    strip = lambda r: {k: v for k, v in r.items() if k not in ("wall_seconds", "dashboard", "clock")}
    assert strip(skip[0]) == strip(every[0])
    # the same frames; without the skip every bare one was decoded and nothing read on it, which is
    # what makes skipping it change nothing; with it, a sample
    assert (cam_skip["frames"], cam_skip["bare"]) == (cam_every["frames"], cam_every["bare"])
    assert cam_skip["bare"] > cam_skip["frames"] / 2
    assert cam_every["bare_decoded"] == cam_every["bare"] and cam_every["false_reads"] == 0
    assert 0 < cam_skip["bare_decoded"] < cam_skip["bare"] / 5 and cam_skip["false_reads"] == 0
    assert json.loads((tmp_path / "skip" / "trial.json").read_text())["down_camera"]["decode_every_frame"] is False

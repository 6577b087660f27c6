"""An episode's MCAP log: `run_episode(mcap_path=...)` writes Foxglove-schema topics that read
back with their schema names and counts, a colour image decodes to the camera's size, and
`drake-dock replay` summarises the file. A 2 s episode at 160x120 keeps it short."""

import json

import numpy as np
import pytest

from drake_dock.config.scenario import CameraParams, Scenario
from drake_dock.evaluation.episode import prepare_scenario, run_episode
from drake_dock.hardware.replay import analyze_mcap, is_mcap
from drake_dock.util.mcap_log import (
    FoxgloveMcapWriter,
    decode_color,
    read_messages,
    read_summary,
)

EXPECTED_SCHEMAS = {
    "/camera/color": "foxglove.CompressedImage",
    "/camera/depth": "foxglove.RawImage",
    "/camera/calibration": "foxglove.CameraCalibration",
    "/camera/features": "foxglove.ImageAnnotations",
    "/tf": "foxglove.FrameTransforms",
    "/mpc/predicted_path": "foxglove.PosesInFrame",
    "/autonomy/phase": "autonomy.phase",
    "/autonomy/weights": "autonomy.weights",
    "/autonomy/lyapunov": "autonomy.lyapunov",
    "/control/thrust": "control.thrust",
    "/control/solve_time": "control.solve_time",
}


@pytest.fixture(scope="module")
def episode_mcap(tmp_path_factory):
    scenario = Scenario()
    scenario.camera = CameraParams(
        width=160, height=120, fx=125.0, fy=125.0, cx=80.0, cy=60.0, rate_hz=15.0
    )
    scenario.max_duration_s = 2.0
    prepared, _ = prepare_scenario(scenario)
    path = tmp_path_factory.mktemp("mcap") / "episode.mcap"
    run_episode(prepared, plots=False, oracle_station_pose=True, mcap_path=path)
    return path


def test_the_episode_mcap_has_every_topic_with_its_schema(episode_mcap):
    summary = read_summary(episode_mcap)
    schemas = {topic: row["schema"] for topic, row in summary["topics"].items()}
    assert schemas == EXPECTED_SCHEMAS
    counts = {topic: row["messages"] for topic, row in summary["topics"].items()}
    # Signals every 0.05 s, colour every 0.2 s, depth every 0.5 s over 2 s of simulated time.
    assert 38 <= counts["/tf"] <= 42 and counts["/tf"] == counts["/control/thrust"]
    assert 8 <= counts["/camera/color"] <= 11
    assert 3 <= counts["/camera/depth"] <= 5
    assert counts["/camera/calibration"] == 1
    assert 1.8 <= summary["duration_s"] <= 2.0


def test_an_image_and_the_signals_decode(episode_mcap):
    topics = ["/camera/color", "/camera/depth", "/tf", "/autonomy/phase"]
    first = {}
    for topic, _, message in read_messages(episode_mcap, topics):
        first.setdefault(topic, message)
    rgb = decode_color(first["/camera/color"])
    assert rgb.shape == (120, 160, 3) and rgb.std() > 5  # a rendered scene, not a blank
    depth = first["/camera/depth"]
    assert (depth.width, depth.height, depth.encoding) == (160, 120, "16UC1")
    millimetres = np.frombuffer(depth.data, "<u2")
    assert millimetres.size == 160 * 120 and 300 < np.median(millimetres[millimetres > 0]) < 6000
    frames = {(t.parent_frame_id, t.child_frame_id) for t in first["/tf"].transforms}
    assert {("map", "base_link"), ("base_link", "camera_optical"), ("map", "station")} <= frames
    assert first["/autonomy/phase"]["name"] in ("SEARCH", "ALIGN")


def test_replay_reads_the_mcap_log(episode_mcap, tmp_path, capsys):
    from drake_dock.cli import main

    assert is_mcap(episode_mcap)
    report = analyze_mcap(episode_mcap)
    assert report["phases"] and report["topics"]["/camera/color"]["messages"] > 0
    out = tmp_path / "report.json"
    assert main(["replay", str(episode_mcap), "--json", str(out)]) == 0
    assert "/camera/color" in capsys.readouterr().out
    assert json.loads(out.read_text())["topics"]["/tf"]["schema"] == "foxglove.FrameTransforms"
    assert main(["replay", str(episode_mcap), "--resimulate"]) == 2


def _drawn_frames(monkeypatch, scenario, mcap_path):
    """The robot poses of every colour and depth drawing of a short episode."""
    from drake_dock.sim.rendering import RgbdRenderer

    drawn = []

    def counted(kind, method):
        def draw(self, x, y, yaw, *args):
            drawn.append((kind, x, y, yaw))
            return method(self, x, y, yaw, *args)

        return draw

    for kind, name in (("color", "color_rgba"), ("color", "color_rgba_window"), ("depth", "depth")):
        monkeypatch.setattr(RgbdRenderer, name, counted(kind, getattr(RgbdRenderer, name)))
    run_episode(scenario, plots=False, mcap_path=mcap_path)
    monkeypatch.undo()
    return drawn


def test_recording_draws_no_frame_the_autonomy_does_not(monkeypatch, tmp_path):
    """The recorder takes frames the blob detector and the preprocessor read anyway: the
    camera draws the same frames, once each, with and without the MCAP log (the pipelined
    realistic perception, 30 Hz camera with latency: most frames are read by nobody)."""
    from drake_dock.config.scenario import load_scenario

    scenario = load_scenario("diagrams/sim.yaml")
    scenario.camera = CameraParams(
        width=160, height=120, fx=125.0, fy=125.0, cx=80.0, cy=60.0, latency_s=0.06
    )
    scenario.max_duration_s = 1.5
    prepared, _ = prepare_scenario(scenario)
    without = _drawn_frames(monkeypatch, prepared, None)
    path = tmp_path / "episode.mcap"
    with_log = _drawn_frames(monkeypatch, prepared, path)
    counts = {topic: row["messages"] for topic, row in read_summary(path)["topics"].items()}
    assert counts["/camera/color"] >= 5 and counts["/camera/depth"] >= 2
    assert len(set(with_log)) == len(with_log)  # no frame drawn twice (whole and window)
    for kind in ("color", "depth"):
        before = {frame for frame in without if frame[0] == kind}
        after = [frame for frame in with_log if frame[0] == kind]
        assert before <= set(after)
        # At most one more: the last, taken before a read that the episode's end cut off.
        extra = [frame for frame in after if frame not in before]
        assert extra in ([], after[-1:]), (kind, len(extra))


def test_the_writer_thread_keeps_order_and_reports_its_failure(tmp_path):
    """Images are encoded on the writer's thread: messages read back in the order written,
    and an encoding failure there surfaces in the caller's thread, naming the file."""
    path = tmp_path / "order.mcap"
    writer = FoxgloveMcapWriter(path)
    rgb = np.zeros((8, 8, 3), np.uint8)
    for i in range(40):  # more than MAX_PENDING: the caller waits, nothing is dropped
        writer.write_json("/control/solve_time", i, {"ms": float(i)})
        rgb[:] = i  # the writer copied the image: changing it afterwards changes nothing
        writer.write_color(i, rgb)
    writer.close()
    solve = [m["ms"] for _, _, m in read_messages(path, ["/control/solve_time"])]
    assert solve == [float(i) for i in range(40)]
    colours = [decode_color(m) for _, _, m in read_messages(path, ["/camera/color"])]
    assert [int(round(float(c.mean()))) for c in colours] == list(range(40))

    broken = FoxgloveMcapWriter(tmp_path / "broken.mcap")
    broken.write_color(0, np.zeros((0, 8, 3), np.uint8))  # an empty image: OpenCV refuses it
    with pytest.raises(RuntimeError, match="broken.mcap"):
        broken.close()


def test_a_depth_image_reads_back_in_rounded_millimetres(tmp_path):
    """The depth topic (16UC1): each pixel the nearest millimetre, no return as 0."""
    path = tmp_path / "depth.mcap"
    writer = FoxgloveMcapWriter(path)
    depth = np.random.default_rng(0).uniform(0.3, 4.0, (48, 64)).astype(np.float32)
    depth[0, :3] = np.inf, np.nan, 0.0  # no return
    writer.write_depth(0, depth)
    writer.close()
    ((_, _, message),) = list(read_messages(path, ["/camera/depth"]))
    assert (message.encoding, message.width, message.height) == ("16UC1", 64, 48)
    millimetres = np.frombuffer(message.data, "<u2").reshape(48, 64)
    assert (millimetres[0, :3] == 0).all()
    expected = np.floor(depth[1:].astype(float) * 1000.0 + 0.5)  # half-way cases: none here
    np.testing.assert_array_equal(millimetres[1:], expected.astype(np.uint16))

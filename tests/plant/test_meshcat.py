"""Meshcat: served on localhost only, the station drawn with its taxels, recordings that replay."""

import base64
import fcntl
import json
import re
import shutil
import socket
import struct
import subprocess
import sys
import urllib.request
from pathlib import Path
from urllib.parse import urlparse

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from plant.meshcat_skin import (TAXEL_PREFIX, TaxelStyle, TaxelVisualizer, color_table, force_levels,
                                save_recording, start_meshcat, start_recording)
from plant.station import StationConfig, build_sim_station

CHROMIUM = "/usr/bin/chromium"
RENDER = Path(__file__).resolve().parents[2] / "benchmarks" / "render_recording.py"
# Fingers straight, thumb opposed: the thumb tip rests on the object at x = 0.07 (~2.7 N at 0.3 s).
COMMAND = np.array([0.0] * 12 + [1.2, 0.5, 0.0, 0.0])


def messages(html: str):
    """The msgpack payloads a StaticHtml page replays (base64 ``data:`` URLs), as bytes."""
    return [base64.b64decode(m) for m in re.findall(r'data:application/octet-binary;base64,([A-Za-z0-9+/=]+)', html)]


def ipv4_addresses():
    """This machine's IPv4 interface addresses (Linux ioctl SIOCGIFADDR)."""
    found = set()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for _, name in socket.if_nameindex():
            try:
                packed = fcntl.ioctl(s.fileno(), 0x8915, struct.pack("256s", name.encode()[:15]))
                found.add(socket.inet_ntoa(packed[20:24]))
            except OSError:
                pass
    return found


@pytest.fixture(scope="module")
def meshcat():
    return start_meshcat()


@pytest.fixture(scope="module")
def recording(meshcat, tmp_path_factory):
    """0.3 s of the station with the thumb on the object, recorded and saved."""
    station = build_sim_station(StationConfig(), meshcat=meshcat)
    context = station.diagram.CreateDefaultContext()
    station.diagram.GetInputPort("hand.position_command").FixValue(context, COMMAND)
    station.set_object_pose(context, 0.07, 0.0, 0.0)
    start_recording(meshcat)
    Simulator(station.diagram, context).AdvanceTo(0.3)
    meshcat.StopRecording()
    path = save_recording(meshcat, tmp_path_factory.mktemp("meshcat") / "recording.html")
    taxels = station.diagram.GetSubsystemByName("taxel_visualizer")
    return path, taxels, station


def test_meshcat_serves_on_localhost_only(meshcat):
    url = urlparse(meshcat.web_url())
    assert url.hostname in ("localhost", "127.0.0.1")
    with urllib.request.urlopen(meshcat.web_url(), timeout=10) as response:
        page = response.read().decode("utf-8", "replace")
    assert response.status == 200 and "<html" in page.lower() and "meshcat" in page.lower()
    for ip in sorted(a for a in ipv4_addresses() if not a.startswith("127.")):  # not on other interfaces
        with pytest.raises(OSError):
            socket.create_connection((ip, url.port), timeout=2).close()


def test_color_scale():
    style = TaxelStyle(full_scale=2.0, levels=10)
    levels = force_levels(np.array([-1.0, np.nan, 0.0, 0.05, 1.0, 2.0, 9.0]), style)
    assert levels.tolist() == [0, 0, 0, 0, 5, 10, 10]
    table = color_table(style)
    assert table.shape == (11, 4)
    np.testing.assert_allclose(table[0, :3], style.zero)
    np.testing.assert_allclose(table[5, :3], style.half)
    np.testing.assert_allclose(table[-1, :3], style.full)
    assert np.all(np.diff(table[:, 2]) <= 0)  # blue drains away as force grows


class _FakeAnimation:
    def __init__(self):
        self.keys = []

    def start_time(self):
        return 0.0

    def frame(self, t):
        return int(np.floor(t * 64.0 + 1e-9))

    def SetProperty(self, frame, path, prop, value):
        self.keys.append((frame, path, prop, tuple(value)))


class _FakeMeshcat:
    """Records what the visualiser sends."""

    def __init__(self):
        self.animation, self.live, self.transforms, self.objects = _FakeAnimation(), [], [], []

    def get_mutable_recording(self):
        return self.animation

    def Delete(self, path):
        pass

    def SetObject(self, path, shape, rgba):
        self.objects.append(path)

    def SetTransform(self, path, X, time=None):
        self.transforms.append((path, time))

    def SetProperty(self, path, prop, value, time=None):
        self.live.append((path, prop, tuple(value)))


def test_taxel_colour_keys_hold_until_the_change():
    """A taxel loaded at the third publish: its old colour is keyed at the second publish's frame
    and the new one at the third; untouched taxels get no keys."""
    station = build_sim_station(StationConfig(with_skin=False))
    fake = _FakeMeshcat()
    viz = TaxelVisualizer(station.plant, station.layout, fake, station.hand)
    context = viz.CreateDefaultContext()
    poses = station.plant.get_body_poses_output_port().Eval(
        station.plant.GetMyContextFromRoot(station.diagram.CreateDefaultContext()))
    viz.GetInputPort("body_poses").FixValue(context, poses)
    n = station.layout.num_taxels
    forces = np.zeros(3 * n)
    viz.GetInputPort("tactile").FixValue(context, forces)
    viz._initialize(context)
    assert len(fake.objects) == n and all(p.startswith(TAXEL_PREFIX + "/") for p in fake.objects)
    context.SetTime(0.05)
    viz.ForcedPublish(context)
    forces[3 * 7 + 2] = 1.0
    viz.GetInputPort("tactile").FixValue(context, forces)
    context.SetTime(0.10)
    viz.ForcedPublish(context)
    table = color_table(TaxelStyle())
    path = viz.paths[7] + "/<object>"
    assert fake.animation.keys == [(3, path, "material.color", tuple(table[0])),
                                   (6, path, "material.color", tuple(table[-1]))]
    assert fake.live == [(path, "color", tuple(table[-1]))]
    assert viz.shown_levels[7] == TaxelStyle().levels and viz.shown_levels.sum() == TaxelStyle().levels
    bodies = {p for p, _ in fake.transforms}
    assert len(bodies) == len(set(station.layout.bodies)) and {t for _, t in fake.transforms} == {0.0, 0.05, 0.10}


def test_recording_is_self_contained_with_taxels(recording):
    path, taxels, station = recording
    html = path.read_text(encoding="utf-8")
    assert path.stat().st_size > 100_000 and "<html" in html.lower()
    assert not re.search(r"<script[^>]*\ssrc\s*=\s*[\"']?(https?:)?//", html, re.I)
    assert not re.search(r"<link[^>]*\shref\s*=\s*[\"']?(https?:)?//", html, re.I)
    payloads = messages(html)
    objects = [p for p in payloads if b"set_object" in p and TAXEL_PREFIX.encode() + b"/" in p]
    assert len(objects) == station.layout.num_taxels
    animation = [p for p in payloads if b"set_animation" in p]
    assert len(animation) == 1
    anim = animation[0]
    assert b"/drake/visualizer/allegro_hand_right" in anim  # the hand moves
    assert f"{TAXEL_PREFIX}/link_15_tip".encode() in anim  # the taxels move with their bodies
    assert b"material.color" in anim  # and change colour
    assert taxels.publish_count >= 6  # every 0.05 s over 0.3 s
    loaded = np.flatnonzero(taxels.shown_levels > 0)
    assert loaded.size > 0 and set(station.layout.bodies[loaded]) <= {"link_15_tip", "link_15", "link_14"}


@pytest.mark.browser
def test_recording_renders_the_hand_in_chromium(recording, tmp_path):
    if shutil.which(CHROMIUM) is None:
        pytest.skip(f"{CHROMIUM} not installed (apt-get install -y chromium)")
    path, _, _ = recording
    shot = tmp_path / "shot.png"
    run = subprocess.run([sys.executable, str(RENDER), str(path), "--out", str(shot)],
                         capture_output=True, text=True, timeout=400)
    assert run.returncode == 0, run.stdout + run.stderr[-3000:]
    result = json.loads(run.stdout.strip().splitlines()[-1])
    assert result["nonblank"] and shot.stat().st_size > 10_000
    assert result["hand_pixels"] > 10_000  # of 800 x 600; the hand fills ~8 % of the view
    assert result["taxel_pixels"] > 1_000

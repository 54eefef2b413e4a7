"""The Python client against a real server started here (port 0, a SQLite file in a temp
folder): it maps as ratslam-client does, resumes after a restart, and turns bad input into
the documented exceptions. RATSLAM_BUILD names the build folder (tests/CMakeLists.txt)."""

import os
import signal
import subprocess
import time

import grpc
import pytest

import ratslam

BUILD = os.environ.get("RATSLAM_BUILD", os.path.join(os.path.dirname(__file__), "..", "..", "..", "build"))
SERVER = os.path.join(BUILD, "server", "ratslam-server")
CLIENT = os.path.join(BUILD, "client", "ratslam-client")
SIM = os.path.join(BUILD, "sim", "ratslam-sim")
CONFIG = os.path.join(os.path.dirname(__file__), "..", "..", "..", "config", "sim_loop.pbtxt")


class Server:
    """ratslam-server on 127.0.0.1:0 over `db`; `address` is what it listens on."""

    def __init__(self, db, log, *extra):
        self.log = log
        start = os.path.getsize(log) if os.path.exists(log) else 0  # a log an earlier server wrote to
        self.process = subprocess.Popen([SERVER, "--listen", "127.0.0.1:0", "--db", db, *extra],
                                        stdout=open(log, "a"), stderr=subprocess.STDOUT)
        self.address = None
        for _ in range(1000):
            with open(log) as f:
                f.seek(start)
                for line in f:
                    if line.startswith("listening on "):
                        self.address = line[len("listening on "):].strip()
            if self.address or self.process.poll() is not None:
                break
            time.sleep(0.01)
        assert self.address, open(log).read()

    def stop(self):
        self.process.send_signal(signal.SIGTERM)
        assert self.process.wait(timeout=30) == 0, open(self.log).read()


@pytest.fixture(scope="session")
def loop_frames(tmp_path_factory):
    """The simulated loop as an image folder with odometry.csv (ratslam-sim)."""
    folder = tmp_path_factory.mktemp("loop")
    subprocess.run([SIM, "--route", "loop", "--out", str(folder), "--quiet"], check=True)
    return str(folder)


@pytest.fixture
def server(tmp_path):
    s = Server(str(tmp_path / "maps.db"), str(tmp_path / "server.log"))
    yield s
    if s.process.poll() is None:
        s.stop()


def options():
    """config/sim_loop.pbtxt, the loop's options, as a RatSlamOptions message."""
    from google.protobuf import text_format

    with open(CONFIG) as f:
        return text_format.Parse(f.read(), ratslam.options_pb2.RatSlamOptions())


def test_streaming_a_folder_maps_what_ratslam_client_maps(server, loop_frames, tmp_path):
    subprocess.run([CLIENT, "--server", server.address, "maps", "create", "by-cpp", "--config", CONFIG], check=True,
                   stdout=subprocess.DEVNULL)
    trajectory = tmp_path / "cpp.tum"
    subprocess.run([CLIENT, "--server", server.address, "stream", "--map", "by-cpp", "--dataset", loop_frames,
                    "--quiet", "--out", str(trajectory)], check=True, stdout=subprocess.DEVNULL)
    cpp_poses = [tuple(float(v) for v in line.split()[1:3]) for line in open(trajectory) if not line.startswith("#")]

    with ratslam.Client(server.address) as client:
        client.create_map("by-python", options())
        updates = list(client.stream("by-python", ratslam.folder_frames(loop_frames)))
        assert [u.seq for u in updates] == list(range(1, len(updates) + 1))
        assert len(updates) == len(cpp_poses) == 749
        created = [u.landmark.id for u in updates if u.landmark.kind == ratslam.slam_pb2.LandmarkEvent.KIND_CREATED]
        assert len(created) > 10
        for update, (x, y) in zip(updates, cpp_poses):
            assert update.pose.x == pytest.approx(x, abs=1e-6) and update.pose.y == pytest.approx(y, abs=1e-6)
        python_stats, cpp_stats = client.stats("by-python"), client.stats("by-cpp")
        assert (python_stats.landmarks, python_stats.experiences, python_stats.links) == \
            (cpp_stats.landmarks, cpp_stats.experiences, cpp_stats.links)
        assert python_stats.landmarks == len(created)

        graph = client.graph("by-python", page_size=100)  # several pages
        assert len(graph.experiences) == python_stats.experiences
        assert len(graph.landmarks) == python_stats.landmarks
        assert graph.experiences[0].id == 0 and graph.experiences[-1].id == python_stats.experiences - 1
        assert 'ratslam_frames_received_total{map="by-python",mode="mapping"} 749' in client.metrics()
        assert [m.name for m in client.list_maps()] == ["by-cpp", "by-python"]

        found = client.localize("by-python", os.path.join(loop_frames, "000300.png"))
        assert found.status == ratslam.slam_pb2.LocalizeResponse.STATUS_FOUND


def test_a_session_resumes_after_the_server_restarts(tmp_path, loop_frames):
    db, log = str(tmp_path / "maps.db"), str(tmp_path / "server.log")
    frames = list(ratslam.folder_frames(loop_frames))
    first = Server(db, log)
    with ratslam.Client(first.address) as client:
        client.create_map("loop", options())
        mapped = list(client.stream("loop", frames[:300], client_name="robot"))
        assert len(mapped) == 300
        before = client.stats("loop")
    first.stop()

    second = Server(db, log)
    try:
        with ratslam.Client(second.address) as client:
            assert client.stats("loop").experiences == before.experiences  # kept across the restart
            rest = list(client.stream("loop", frames[300:], client_name="robot", resume=True))
            assert len(rest) == len(frames) - 300
            assert [u.seq for u in rest[:3]] == [1, 2, 3]  # a stream numbers its own frames
            # Where the robot was: the pose goes on from the last one before the restart
            # (a fresh session would begin at the origin).
            last, resumed = mapped[-1].pose, rest[0].pose
            assert abs(resumed.x - last.x) + abs(resumed.y - last.y) < 2.0, (last, resumed)
            assert abs(last.x) + abs(last.y) > 10
            assert client.stats("loop").experiences > before.experiences
            # Resuming carries the clock on: the first frames again are refused, by field.
            with pytest.raises(ratslam.InvalidArgument):
                list(client.stream("loop", frames[:5], client_name="robot", resume=True))
    finally:
        second.stop()


def test_bad_input_raises_the_documented_exceptions(server, loop_frames, tmp_path):
    with ratslam.Client(server.address) as client:
        with pytest.raises(ratslam.NotFound) as missing:
            client.stats("no-such-map")
        assert missing.value.code == grpc.StatusCode.NOT_FOUND and "no-such-map" in missing.value.message

        client.create_map("loop", options())
        with pytest.raises(ratslam.AlreadyExists):
            client.create_map("loop")
        with pytest.raises(ratslam.InvalidArgument) as bad_name:
            client.create_map("../etc")
        assert bad_name.value.field == "map"

        # Pixels that are not what the frame says: the field at fault is named.
        wrong = ratslam.slam_pb2.Image(data=b"\0" * 100, encoding=ratslam.slam_pb2.Image.ENCODING_GRAY8, width=11,
                                       height=10)
        frame = ratslam.frame(wrong, timestamp=0.0)
        with pytest.raises(ratslam.InvalidArgument) as bad_frame:
            list(client.stream("loop", [frame]))
        assert bad_frame.value.field is not None and bad_frame.value.field.startswith("frame.image")

        corrupt = ratslam.frame(b"not a png", timestamp=0.0)
        with pytest.raises(ratslam.InvalidArgument):
            list(client.stream("loop", [corrupt]))

        nan = ratslam.frame(os.path.join(loop_frames, "000000.png"), timestamp=0.0, v_trans=float("nan"))
        with pytest.raises(ratslam.InvalidArgument) as bad_odometry:
            list(client.stream("loop", [nan]))
        assert "odometry" in (bad_odometry.value.field or "")

        with pytest.raises(ValueError):
            list(client.stream("loop", [], mode="sideways"))
        with pytest.raises(FileExistsError):
            client.export_map("loop", __file__)


def test_tokens_are_asked_for_and_the_read_only_one_cannot_write(tmp_path):
    (tmp_path / "token").write_text("rw-token\n")
    (tmp_path / "ro-token").write_text("ro-token\n")
    config = tmp_path / "server.pbtxt"
    config.write_text(f'access_token_file: "{tmp_path / "token"}"\nread_only_token_file: "{tmp_path / "ro-token"}"\n')
    s = Server(str(tmp_path / "maps.db"), str(tmp_path / "server.log"), "--config", str(config))
    try:
        with ratslam.Client(s.address) as nobody:
            with pytest.raises(ratslam.Unauthenticated) as refused:
                nobody.list_maps()
            assert refused.value.code == grpc.StatusCode.UNAUTHENTICATED
        with ratslam.Client(s.address, token_file=str(tmp_path / "token")) as writer:
            writer.create_map("loop", options())
        with ratslam.Client(s.address, token="ro-token") as reader:
            assert [m.name for m in reader.list_maps()] == ["loop"]
            with pytest.raises(ratslam.Unauthenticated) as denied:
                reader.create_map("another")
            assert denied.value.code == grpc.StatusCode.PERMISSION_DENIED
    finally:
        s.stop()


def test_an_export_imports_back_under_another_name(server, loop_frames, tmp_path):
    with ratslam.Client(server.address) as client:
        client.create_map("loop", options())
        list(client.stream("loop", list(ratslam.folder_frames(loop_frames))[:200]))
        digest = client.export_map("loop", tmp_path / "loop.db")
        assert len(digest) == 64
        copy = client.import_map(tmp_path / "loop.db", name="copy")
        assert copy.name == "copy"
        assert client.stats("copy").experiences == client.stats("loop").experiences


def test_what_the_frames_raise_reaches_the_caller(server, loop_frames):
    def frames():
        yield from list(ratslam.folder_frames(loop_frames))[:5]
        raise KeyError("the camera was unplugged")

    with ratslam.Client(server.address) as client:
        client.create_map("loop", options())
        with pytest.raises(KeyError, match="unplugged"):
            list(client.stream("loop", frames()))
        # The map kept what was answered, and the next stream goes on.
        assert len(list(client.stream("loop", list(ratslam.folder_frames(loop_frames))[:5]))) == 5


def test_a_certificate_name_without_tls_is_a_mistake():
    with pytest.raises(ValueError, match="tls"):
        ratslam.Client("127.0.0.1:1", server_name="maps.example")


def test_a_watcher_sees_the_map_grow_as_it_is_mapped(server, loop_frames):
    import queue
    import threading

    with ratslam.Client(server.address) as client:
        client.create_map("loop", options())
        events = queue.Queue()
        watch = client.watch("loop")

        def read():
            try:
                for event in watch:
                    events.put(event)
            except Exception as e:  # reaches the assertions below
                events.put(e)

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        first = events.get(timeout=10)
        assert not isinstance(first, Exception), first
        assert first.resync and first.stats.experiences == 0

        updates = list(client.stream("loop", list(ratslam.folder_frames(loop_frames))[:150], client_name="robot"))
        stats = client.stats("loop")
        experiences, landmarks, sessions = set(), set(), set()
        while len(experiences) < stats.experiences:
            event = events.get(timeout=10)
            assert not isinstance(event, Exception), event
            assert not event.resync, "a watcher this slow-paced should not lose events"
            experiences.update(e.id for e in event.new_experiences)
            landmarks.update(l.id for l in event.new_landmarks)
            sessions.update(s.client_name for s in event.sessions)
        assert experiences == set(range(stats.experiences))
        assert landmarks == {u.landmark.id for u in updates
                             if u.landmark.kind == ratslam.slam_pb2.LandmarkEvent.KIND_CREATED}
        assert sessions == {"robot"}
        watch.close()  # from this thread: the reader's loop ends, with no exception
        reader.join(timeout=10)
        assert not reader.is_alive()
        while not events.empty():  # the session's end, say, but no error
            assert not isinstance(events.get(), Exception)

        # A watch of a map that is not there raises what the other calls raise.
        with pytest.raises(ratslam.NotFound):
            with client.watch("nowhere") as missing:
                next(iter(missing))

"""The view's web server: a page, its two scripts, the scene, and frames (a websocket live, or
a record's columns to play in the page). Everything it serves is in the package: it works
offline.

It runs aiohttp on a thread and an event loop of its own, so that encoding frames and
writing to a slow browser happen off the flight's loop; each page gets the latest frame
`VIEW_HZ` times a second and frames it could not take in time are skipped, never queued. It
is read-only: nothing the page sends is read, and no route reaches a vehicle. It binds
loopback unless told otherwise.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import threading
import time
from importlib import resources
from pathlib import Path
from typing import Any, Protocol

from aiohttp import WSMsgType, web

from clipswarm_gcs.errors import UserError
from clipswarm_gcs.mission.record import MissionRecord
from clipswarm_gcs.view import DEFAULT_HOST, DEFAULT_PORT
from clipswarm_gcs.view.scene import VIEW_HZ, plan_scene, record_frames

STATIC = ("index.html", "view.js", "sky.js", "view.css")


class Source(Protocol):
    """What a view shows: `mode` is "live" (frames pulled by `frame()`) or "replay" (`frames()`)."""

    mode: str

    def scene(self) -> tuple[int, dict[str, Any]]: ...


class RecordSource:
    """A mission record as a replay: its plan's scene and its frames, computed once."""

    mode = "replay"

    def __init__(self, rec: MissionRecord) -> None:
        if not rec.plan:
            raise UserError(f"{rec.path} holds no plan (the flight was refused before planning): nothing to view")
        from clipswarm_gcs.planning.types import Plan

        self._scene = plan_scene(Plan.from_dict(rec.plan), rec.path.parent.name)
        self._frames = json.dumps(record_frames(rec), separators=(",", ":"))

    def scene(self) -> tuple[int, dict[str, Any]]:
        return 1, self._scene

    def frames(self) -> str:
        return self._frames


class ViewServer:
    """Serve `source` at http://HOST:PORT/ from a background thread; `with` starts and stops it."""

    def __init__(self, source: Source, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, hz: float = VIEW_HZ) -> None:
        self.source, self.host, self.port, self.hz = source, host, port, hz
        self.url = ""
        self.frames_sent = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._stop: asyncio.Event | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None

    def _app(self) -> web.Application:
        app = web.Application()
        static = resources.files("clipswarm_gcs.view") / "static"

        async def page(request: web.Request) -> web.StreamResponse:
            name = request.match_info.get("name") or "index.html"
            if name not in STATIC:
                raise web.HTTPNotFound()
            return web.FileResponse(Path(str(static / name)))

        async def scene(_: web.Request) -> web.Response:
            version, data = self.source.scene()
            return web.json_response({"mode": self.source.mode, "version": version, "scene": data,
                                      "hz": self.hz})

        async def frames(_: web.Request) -> web.Response:
            if self.source.mode != "replay":
                raise web.HTTPNotFound()
            return web.Response(text=self.source.frames(), content_type="application/json")  # type: ignore[attr-defined]

        app.add_routes([web.get("/", page), web.get("/api/scene", scene), web.get("/api/frames", frames),
                        web.get("/api/live", self._live), web.get("/{name}", page)])
        return app

    async def _live(self, request: web.Request) -> web.WebSocketResponse:
        """Push the scene (again whenever it changes) and the latest frame, `hz` times a second."""
        if self.source.mode != "live":
            raise web.HTTPNotFound()
        ws = web.WebSocketResponse(heartbeat=10.0)
        await ws.prepare(request)

        async def drain() -> None:  # read-only: what the page sends is dropped (close frames are handled)
            async for msg in ws:
                if msg.type == WSMsgType.ERROR:
                    break

        reader = asyncio.create_task(drain())
        sent_version = -1
        try:
            while not ws.closed and not reader.done():
                version, data = self.source.scene()
                if version != sent_version:
                    await ws.send_str(json.dumps({"scene": data}))
                    sent_version = version
                await ws.send_str(json.dumps({"frame": self.source.frame()}, separators=(",", ":")))  # type: ignore[attr-defined]
                self.frames_sent += 1
                await asyncio.sleep(1.0 / self.hz)
        except (ConnectionResetError, RuntimeError):
            pass  # the page went away mid-send
        finally:
            reader.cancel()
            await asyncio.gather(reader, return_exceptions=True)
        return ws

    async def _serve(self) -> None:
        runner = web.AppRunner(self._app(), access_log=None)
        await runner.setup()
        try:
            site = web.TCPSite(runner, self.host, self.port)
            await site.start()
            host, port = runner.addresses[0][:2]
            self.url = f"http://{host}:{port}/"
            self._stop = asyncio.Event()
            self._ready.set()
            await self._stop.wait()
        finally:
            await runner.cleanup()

    def _run(self) -> None:
        self._loop = asyncio.new_event_loop()
        try:
            self._loop.run_until_complete(self._serve())
        except BaseException as err:  # reported to start(); the thread must not die silently
            self._error = err
            self._ready.set()
        finally:
            self._loop.close()

    def start(self) -> str:
        """Bind and serve; the URL to open. A port in use is the user's to change (--view-port)."""
        self._thread = threading.Thread(target=self._run, name="view-server", daemon=True)
        self._thread.start()
        self._ready.wait()
        if self._error is not None:
            self._thread.join()
            if isinstance(self._error, OSError):
                raise UserError(f"the view cannot listen on {self.host}:{self.port} ({self._error.strerror}); "
                                "pick another --view-port (0: any free port)") from None
            raise self._error
        return self.url

    def stop(self) -> None:
        if self._loop is not None and self._stop is not None and self._thread is not None:
            with contextlib.suppress(RuntimeError):  # the loop already ended
                self._loop.call_soon_threadsafe(self._stop.set)
            self._thread.join(timeout=5.0)

    def __enter__(self) -> "ViewServer":
        self.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()


def serve_record(record: Path, host: str, port: int, console: Any) -> None:
    """`replay --view`: serve a mission record's replay page until Ctrl-C."""
    source = RecordSource(MissionRecord.load(record))
    with ViewServer(source, host, port) as server:
        console.print(f"view: {server.url} (replay of {record}); Ctrl-C to stop")
        with contextlib.suppress(KeyboardInterrupt):
            while True:  # timed: a Ctrl-C the kernel hands to another of our threads is only seen between sleeps
                time.sleep(0.2)

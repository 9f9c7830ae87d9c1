"""The live operator view in the browser: stdlib ``http.server`` on localhost.

Routes::

    GET  /                       the page (gcs_plugin/ground/_page.py; polls /api/state)
    GET  /api/state              FleetState.snapshot() + the geofences
    GET  /api/frame?vehicle=V    the latest event frame of V (image/jpeg; 404 when none)
    POST /api/ack                {"alert_id": N} or {"all": true} -> {"acked": [ids]}
                                 (Content-Type application/json, same origin only)
    GET  /live.kml               every vehicle's intruders with their trails, KML 2.2
    GET  /live.geojson           the same as GeoJSON (RFC 7946)
    GET  /live-link.kml          a KML NetworkLink to /live.kml refreshed every 2 s: open it
                                 once in Google Earth (or QGIS) for a live map

No internet resources (no map tiles, no CDN): the plan view is SVG in local metres; the map
feeds leave the tiles to the GIS that reads them.
"""

from __future__ import annotations

import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any
from urllib.parse import parse_qs, urlparse

from gcs_plugin.ground._page import PAGE
from gcs_plugin.ground.app import GroundApp
from payload import _json
from payload.export import geojson, kml

MAX_BODY = 4096
KML_TYPE = "application/vnd.google-earth.kml+xml"
LIVE_REFRESH_S = 2.0  # the track lists come at ~10 Hz; a map every 2 s is what a GIS manages


class _Handler(BaseHTTPRequestHandler):
    server: _Server

    def log_message(self, format: str, *args: Any) -> None:
        pass  # the terminal view owns stdout

    def _send(self, code: int, body: bytes, ctype: str) -> None:
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def _json(self, code: int, obj: Any) -> None:
        # NaN as null: a message that brought one (Python's json.loads takes the token) made
        # every /api/state fail, and the operator's page stopped updating
        self._send(code, _json.dumps(obj)[0], "application/json")

    def do_GET(self) -> None:
        url = urlparse(self.path)
        app = self.server.app
        if url.path in ("/", "/index.html"):
            self._send(200, PAGE.encode(), "text/html; charset=utf-8")
        elif url.path == "/api/state":
            snap = app.state.snapshot()
            snap["fences"] = [{"name": f.name, "polygon": [list(v) for v in f.vertices]}
                              for f in app.rules.fences]
            self._json(200, snap)
        elif url.path == "/api/frame":
            vehicle = parse_qs(url.query).get("vehicle", [""])[0]
            jpeg = app.state.frame(vehicle)
            if jpeg:
                self._send(200, jpeg, "image/jpeg")
            else:
                self._json(404, {"error": f"no frame from vehicle {vehicle!r} yet"})
        elif url.path == "/live.kml":
            doc = kml.fleet_document("uas payloads: live intruders", app.state.flights())
            self._send(200, kml.to_bytes(doc), KML_TYPE)
        elif url.path == "/live.geojson":
            fc = geojson.fleet_feature_collection(app.state.flights())
            self._send(200, _json.dumps(fc)[0], "application/geo+json")
        elif url.path == "/live-link.kml":
            addr = self.server.server_address
            host = self.headers.get("Host") or f"{addr[0]!s}:{addr[1]}"
            link = kml.network_link("uas payloads: live intruders", f"http://{host}/live.kml",
                                    LIVE_REFRESH_S)
            self._send(200, kml.to_bytes(link), KML_TYPE)
        else:
            self._json(404, {"error": f"no route {url.path}"})

    def do_POST(self) -> None:
        if urlparse(self.path).path != "/api/ack":
            self._json(404, {"error": f"no route {self.path}"})
            return
        # Any web page the operator has open could otherwise acknowledge (silence) every
        # alert: a cross-site POST of text/plain needs no CORS preflight. One of
        # application/json does, which this server never grants; a foreign Origin is refused
        ctype = (self.headers.get("Content-Type") or "").split(";")[0].strip().lower()
        origin = self.headers.get("Origin")
        if ctype != "application/json" or (
                origin is not None and urlparse(origin).netloc != self.headers.get("Host")):
            self._json(403, {"error": "acknowledge from this server's page (a same-origin "
                                      "POST of application/json)"})
            return
        try:
            n = int(self.headers.get("Content-Length") or 0)
        except ValueError:  # before: the handler raised and the client got no answer
            n = -1
        if not 0 < n <= MAX_BODY:
            self._json(400, {"error": f"body of {n} bytes; expected 1..{MAX_BODY}"})
            return
        try:
            req = json.loads(self.rfile.read(n))
            if req.get("all") is True:
                target = None
            elif isinstance(req.get("alert_id"), int):
                target = int(req["alert_id"])
            else:
                raise ValueError("expected {\"alert_id\": <int>} or {\"all\": true}")
        except (ValueError, AttributeError) as exc:
            self._json(400, {"error": str(exc)})
            return
        done = self.server.app.ack(target, by="browser")
        self._json(200, {"acked": [a.alert_id for a in done]})


class _Server(ThreadingHTTPServer):
    daemon_threads = True

    def __init__(self, addr: tuple[str, int], app: GroundApp) -> None:
        self.app = app
        super().__init__(addr, _Handler)


class WebView:
    """Serves the operator view of ``app`` at ``http://host:port/`` (port 0: any free)."""

    def __init__(self, app: GroundApp, host: str = "127.0.0.1", port: int = 0) -> None:
        self._srv = _Server((host, port), app)
        self.host, self.port = host, int(self._srv.server_address[1])
        self._thread = threading.Thread(target=self._srv.serve_forever, name="ground-web",
                                        daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    def close(self) -> None:
        self._srv.shutdown()
        self._srv.server_close()
        self._thread.join(2.0)

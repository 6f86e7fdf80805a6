"""Fleet files: which vehicle holds which cable, how to reach it, and the safety limits.

TOML, documented in groundstation/fleet/README.md and missions/fleet.toml. Paths inside the
file are relative to the file. Errors name the file, the field and what is allowed.
"""

from __future__ import annotations

import json
import math
import os
import re
import stat
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

from groundstation import px4
from groundstation.atomicfile import write_atomic
from groundstation.model import PayloadParams
from groundstation.tomlfile import is_finite_number, read_text, read_toml

GAMEPAD_TIMEOUT_MIN_S = 0.1
_URL_SCHEMES = ("udpin://", "udpout://", "udp://", "tcpin://", "tcpout://", "tcp://", "serial://")
_NET_URL = re.compile(r"^(udpin|udpout|udp|tcpin|tcpout|tcp)://([A-Za-z0-9.\-]*):([0-9]{1,5})$")
_SERIAL_URL = re.compile(r"^serial://(/[^\s:]+)(?::([0-9]{1,7}))?$")
_VEHICLE_KEYS = {"cable", "url", "system_id", "params", "signing"}
_PAYLOAD_KEYS = {"url", "system_id", "model", "virtual", "signing"}
_SIGNING_KEYS = {"key", "link_id", "required"}
_AIRFRAME_KEYS = {"mass_kg", "drag_n_per_mps", "response"}
RESPONSE_AXES = ("north", "east", "down")
# [airframe.response.AXIS] fields: (low, high, unit), both ends allowed, finite values only
# (−∞: no lower bound; a fit 100·(1 − ‖y − ŷ‖/‖y − ȳ‖) % has none).
RESPONSE_FIELDS = {
    "natural_frequency_radps": (0.3, 60.0, "rad/s"),
    "damping_ratio": (0.05, 3.0, ""),
    "delay_s": (0.0, 0.5, "s"),
    "fit_percent": (-math.inf, 100.0, "%"),
    "rise_time_s": (0.01, 30.0, "s"),
    "overshoot_percent": (0.0, 500.0, "%"),
}


_COUNT_WORDS = (
    "none",
    "the one",
    "both",
    "all three",
    "all four",
    "all five",
    "all six",
    "all seven",
    "all eight",
    "all nine",
    "all ten",
)


def all_of(n_vehicles: int) -> str:
    """ "all four", "all three", "both": a fleet's own count, as messages say it."""
    return _COUNT_WORDS[n_vehicles] if n_vehicles < len(_COUNT_WORDS) else f"all {n_vehicles}"


class FleetConfigError(ValueError):
    """A fleet file that cannot be used."""


@dataclass(frozen=True)
class LinkSigning:
    """MAVLink 2 signing on one link (groundstation/fleet/signing.py): the key file, the
    link ID this ground station signs with, and whether an unsigned vehicle may fly."""

    key_path: Path
    link_id: int = 0
    required: bool = True


@dataclass(frozen=True)
class VehicleSlot:
    """One vehicle: the cable it holds (1-based, the model's attachment order), its link."""

    cable: int
    url: str
    system_id: int
    params_path: Path | None = None
    signing: LinkSigning | None = None

    @property
    def name(self) -> str:
        return f"vehicle{self.cable}"


@dataclass(frozen=True)
class PayloadSource:
    """The MAVLink system that sends the payload's ODOMETRY (payload autopilot or mocap).

    `virtual`: the payload is simulated from the vehicles' positions (`groundstation mock
    --virtual-payload`), so the vehicles feel no cables: the runner sends no cable-pull
    feed-forward, and the vehicles' battery power carries no payload load."""

    url: str
    system_id: int
    virtual: bool = False
    signing: LinkSigning | None = None


FRAME_ORIGINS = ("shared", "gps")
FRAME_HEIGHTS = ("origins", "ground")


@dataclass(frozen=True)
class Frames:
    """How each vehicle's local NED frame relates to the payload source's.

    `shared`: every vehicle reports positions in the payload's frame (motion capture, or the
    mock's one frame). `gps`: each vehicle's EKF has its own origin (its first GPS fix); the
    fleet reads every vehicle's and the payload source's GPS_GLOBAL_ORIGIN and carries each
    vehicle's positions and setpoints across by the difference.

    `heights` (with `gps` only): `origins` takes the heights across by the origins'
    altitudes too; `ground` takes each vehicle's height from where it stands when the fleet
    connects: on the ground, at height 0 of the payload's frame (whose origin is then on the
    take-off ground), as a team zeroes heights at take-off. A GPS origin's altitude is the
    first fix's, metres off (a standalone receiver's vertical error is about 2 m; four of
    them put four origins 0.7 and 1.6 m apart in height in two flights on the multilift
    physics)."""

    origins: str = "shared"
    heights: str = "origins"


@dataclass(frozen=True)
class Limits:
    """Preflight thresholds and the monitors' bounds (units in the names)."""

    link_timeout_s: float = 0.5
    payload_stale_s: float = 0.3
    battery_reserve_frac: float = 0.5
    battery_critical_frac: float = 0.15
    tracking_error_max_m: float = 0.6
    sector_margin_deg: float = 10.0
    gamepad_timeout_s: float = 0.5
    stall_timeout_s: float = 0.5
    offboard_loss_timeout_s: float = px4.COM_OF_LOSS_T_S
    descent_speed_mps: float = 0.5
    lift_height_m: float = 0.5
    climb_speed_mps: float = 0.5

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (is_finite_number(value) and value > 0):
                raise ValueError(f"limits.{f.name} = {value!r}: allowed a finite number > 0")
        for name in ("battery_reserve_frac", "battery_critical_frac"):
            if not getattr(self, name) < 1:
                raise ValueError(f"limits.{name} = {getattr(self, name)!r}: allowed (0, 1)")
        if self.gamepad_timeout_s < GAMEPAD_TIMEOUT_MIN_S:
            raise ValueError(
                f"limits.gamepad_timeout_s = {self.gamepad_timeout_s!r}: allowed ≥ "
                f"{GAMEPAD_TIMEOUT_MIN_S} (10 polls of the 100 Hz gamepad reader)"
            )
        if self.battery_critical_frac >= self.battery_reserve_frac:
            raise ValueError("limits.battery_critical_frac must be below battery_reserve_frac")


@dataclass(frozen=True)
class AxisResponse:
    """One axis's closed-loop response to the ground station's setpoints, as measured by
    `groundstation response`: second order plus delay (ω_n, ζ, τ) and how well it fits the
    chirp, and the step's rise time (10–90 %) and overshoot."""

    natural_frequency_radps: float
    damping_ratio: float
    delay_s: float
    fit_percent: float
    rise_time_s: float
    overshoot_percent: float


@dataclass(frozen=True)
class VehicleResponse:
    """`[airframe.response]`: the response per NED axis and where it was measured."""

    north: AxisResponse
    east: AxisResponse
    down: AxisResponse
    measured_on: str = ""


@dataclass(frozen=True)
class FleetConfig:
    """The whole fleet: vehicles in cable order, payload source, model, limits."""

    vehicles: tuple[VehicleSlot, ...]
    payload: PayloadSource
    model: PayloadParams = field(default_factory=PayloadParams)
    limits: Limits = field(default_factory=Limits)
    source: str = "fleet"
    vehicle_mass_kg: float = 1.5
    frames: Frames = field(default_factory=Frames)
    vehicle_drag_n_per_mps: float = 0.0  # linear drag of one vehicle, N per m/s of airspeed
    vehicle_response: VehicleResponse | None = None


def _need(table: dict, key: str, where: str, kind: type | tuple[type, ...]):
    if not isinstance(table, dict):
        raise FleetConfigError(f"{where}: must be a table")
    if key not in table:
        raise FleetConfigError(f"{where}: missing field {key}")
    value = table[key]
    if not isinstance(value, kind) or isinstance(value, bool):
        raise FleetConfigError(f"{where}.{key} = {value!r}: expected {kind}")
    return value


def _check_url(url: str, where: str) -> str:
    """A MAVSDK connection URL: `scheme://host:port` (port 1..65535) or `serial://PATH[:BAUD]`."""
    if not url.startswith(_URL_SCHEMES):
        raise FleetConfigError(f"{where}.url = {url[:80]!r}: allowed schemes {list(_URL_SCHEMES)}")
    net, serial = _NET_URL.match(url), _SERIAL_URL.match(url)
    if net and 1 <= int(net.group(3)) <= 65535:
        return url
    if serial and (serial.group(2) is None or 1 <= int(serial.group(2)) <= 4_000_000):
        return url
    raise FleetConfigError(
        f"{where}.url = {url[:80]!r}: allowed SCHEME://HOST:PORT with PORT in 1..65535 "
        f"(HOST may be empty), or serial:///dev/PATH[:BAUD] with BAUD in 1..4000000"
    )


def link_of(url: str) -> tuple[str, ...]:
    """What a checked URL takes, so two slots on one link can be refused: the local port
    for listening kinds (udpin, tcpin, and udp:// to an empty or zero host, as MAVSDK reads
    it), the remote host:port for outgoing kinds (udpout, tcpout, tcp, udp:// to a host),
    the device for serial."""
    if serial := _SERIAL_URL.match(url):
        return ("serial device", os.path.normpath(serial.group(1)))
    scheme, host, port = _NET_URL.match(url).groups()
    if scheme in ("udpin", "tcpin") or (scheme == "udp" and host in ("", "0.0.0.0")):
        return (f"{scheme[:3].upper()} listening port", str(int(port)))
    host = "127.0.0.1" if host.lower() == "localhost" else host.lower()
    return (f"{scheme[:3].upper()} link to", f"{host}:{int(port)}")


def _check_links_distinct(slots: list[tuple[str, str]], source: str) -> None:
    """Refuse two slots (`where`, url) on one link, naming the later and the one before."""
    seen: dict[tuple[str, ...], str] = {}
    for where, url in slots:
        link = link_of(url)
        if link in seen:
            raise FleetConfigError(
                f"{source}: {where}.url = {url!r}: the same link as {seen[link]}.url "
                f"({link[0]} {link[1]}); allowed a link no other vehicle or the payload uses"
            )
        seen[link] = where


def _check_known(table, allowed: set[str], where: str) -> None:
    if not isinstance(table, dict):
        raise FleetConfigError(f"{where}: must be a table")
    if unknown := sorted(set(table) - allowed):
        raise FleetConfigError(f"{where}: unknown field(s) {unknown}; allowed {sorted(allowed)}")


def _check_sysid(value: int, where: str) -> int:
    if not 1 <= value <= 255:
        raise FleetConfigError(f"{where}.system_id = {value}: allowed 1..255")
    return value


def _parse_signing(table, where: str, base_dir: Path) -> LinkSigning | None:
    """`signing = { key = "PATH", link_id = 0..255, required = true }` (or absent)."""
    if table is None:
        return None
    _check_known(table, _SIGNING_KEYS, f"{where}.signing")
    key = _need(table, "key", f"{where}.signing", str)
    if not key or not key.isprintable():
        raise FleetConfigError(f"{where}.signing.key = {key!r}: allowed a file path (text)")
    link_id = table.get("link_id", 0)
    if not isinstance(link_id, int) or isinstance(link_id, bool) or not 0 <= link_id <= 255:
        raise FleetConfigError(f"{where}.signing.link_id = {link_id!r}: allowed 0..255")
    required = table.get("required", True)
    if not isinstance(required, bool):
        raise FleetConfigError(f"{where}.signing.required = {required!r}: allowed true or false")
    return LinkSigning((base_dir / key).resolve(), link_id, required)


def parse_fleet(doc: dict, source: str = "fleet", base_dir: Path | None = None) -> FleetConfig:
    """Build a FleetConfig from a parsed TOML document; refuses duplicate IDs or cables."""
    base_dir = base_dir or Path.cwd()
    known = {"vehicles", "payload", "limits", "airframe", "frames"}
    if unknown := sorted(set(doc) - known):
        raise FleetConfigError(f"{source}: unknown table(s) {unknown}; allowed {sorted(known)}")
    raw_vehicles = doc.get("vehicles")
    if not isinstance(raw_vehicles, list) or not raw_vehicles:
        raise FleetConfigError(f"{source}: needs [[vehicles]] entries, one per cable")
    payload_doc = doc.get("payload")
    if not isinstance(payload_doc, dict):
        raise FleetConfigError(f"{source}: missing table [payload]")
    _check_known(payload_doc, _PAYLOAD_KEYS, f"{source}: payload")
    model_over = payload_doc.get("model", {})
    try:
        model = PayloadParams().with_overrides(model_over, f"{source}: payload.model")
    except ValueError as exc:
        raise FleetConfigError(str(exc)) from exc
    vehicles = []
    for k, v in enumerate(raw_vehicles):
        where = f"{source}: vehicles[{k}]"
        _check_known(v, _VEHICLE_KEYS, where)
        cable = _need(v, "cable", where, int)
        url = _check_url(_need(v, "url", where, str), where)
        sysid = _check_sysid(_need(v, "system_id", where, int), where)
        params = v.get("params")
        if params is not None and (not isinstance(params, str) or not params.isprintable()):
            raise FleetConfigError(f"{where}.params = {params!r}: allowed a file path (text)")
        path = (base_dir / params).resolve() if params is not None else None
        if path is not None and not path.is_file():
            raise FleetConfigError(f"{where}.params: no such file {path}")
        signing = _parse_signing(v.get("signing"), where, base_dir)
        vehicles.append(VehicleSlot(cable, url, sysid, path, signing))
    vehicles.sort(key=lambda s: s.cable)
    cables = [s.cable for s in vehicles]
    if cables != list(range(1, model.n_cables + 1)):
        raise FleetConfigError(
            f"{source}: vehicles[].cable = {cables}: the payload has {model.n_cables} cables, "
            f"each needs exactly one vehicle (1..{model.n_cables})"
        )
    where = f"{source}: payload"
    virtual = payload_doc.get("virtual", False)
    if not isinstance(virtual, bool):
        raise FleetConfigError(f"{where}.virtual = {virtual!r}: allowed true or false")
    payload = PayloadSource(
        _check_url(_need(payload_doc, "url", where, str), where),
        _check_sysid(_need(payload_doc, "system_id", where, int), where),
        virtual,
        _parse_signing(payload_doc.get("signing"), where, base_dir),
    )
    links = [(f"vehicles[{k}]", v["url"]) for k, v in enumerate(raw_vehicles)]
    _check_links_distinct([*links, ("payload", payload.url)], source)
    ids = [s.system_id for s in vehicles] + [payload.system_id]
    if len(set(ids)) != len(ids):
        raise FleetConfigError(f"{source}: system IDs {ids} must be distinct")
    limits_doc = doc.get("limits", {})
    if not isinstance(limits_doc, dict):
        raise FleetConfigError(f"{source}: limits: must be a table")
    allowed = {f.name for f in fields(Limits)}
    if unknown := sorted(set(limits_doc) - allowed):
        raise FleetConfigError(f"{source}: unknown limits {unknown}; allowed {sorted(allowed)}")
    for key, value in limits_doc.items():
        if not is_finite_number(value):
            raise FleetConfigError(
                f"{source}: limits.{key} = {str(value)[:40]!r}: allowed a finite number > 0"
            )
    try:
        limits = Limits(**{k: float(v) for k, v in limits_doc.items()})
    except (TypeError, ValueError) as exc:
        raise FleetConfigError(f"{source}: {exc}") from exc
    airframe = doc.get("airframe", {})
    _check_known(airframe, _AIRFRAME_KEYS, f"{source}: airframe")
    mass = airframe.get("mass_kg", 1.5)
    if not is_finite_number(mass) or not 0 < mass < 100:
        raise FleetConfigError(
            f"{source}: airframe.mass_kg = {str(mass)[:40]!r}: allowed (0, 100) kg"
        )
    drag = airframe.get("drag_n_per_mps", 0.0)
    if not is_finite_number(drag) or not 0 <= drag < 20:
        raise FleetConfigError(
            f"{source}: airframe.drag_n_per_mps = {str(drag)[:40]!r}: allowed [0, 20) N per m/s"
        )
    response = None
    if "response" in airframe:
        response = parse_response(airframe["response"], f"{source}: airframe.response")
    frames_doc = doc.get("frames", {})
    if not isinstance(frames_doc, dict) or sorted(set(frames_doc) - {"origins", "heights"}):
        raise FleetConfigError(f"{source}: [frames] allows only the fields origins and heights")
    origins = frames_doc.get("origins", "shared")
    if origins not in FRAME_ORIGINS:
        raise FleetConfigError(
            f"{source}: frames.origins = {origins!r}: allowed {', '.join(FRAME_ORIGINS)}"
        )
    heights = frames_doc.get("heights", "origins")
    if heights not in FRAME_HEIGHTS:
        raise FleetConfigError(
            f"{source}: frames.heights = {heights!r}: allowed {', '.join(FRAME_HEIGHTS)}"
        )
    if heights == "ground" and origins != "gps":
        raise FleetConfigError(
            f"{source}: frames.heights = 'ground' needs frames.origins = 'gps' (a shared "
            "frame has its heights already)"
        )
    return FleetConfig(
        tuple(vehicles),
        payload,
        model,
        limits,
        source,
        float(mass),
        Frames(origins, heights),
        float(drag),
        response,
    )


def response_range(name: str) -> str:
    """The allowed range of `[airframe.response.AXIS]`'s field `name`, as errors say it."""
    lo, hi, unit = RESPONSE_FIELDS[name]
    low = "(-∞" if lo == -math.inf else f"[{lo:g}"
    return f"{low}, {hi:g}] {unit}".rstrip()


def parse_response(table, where: str) -> VehicleResponse:
    """`[airframe.response]` (tables north, east, down of :data:`RESPONSE_FIELDS`, and an
    optional text `measured_on`); FleetConfigError naming the field and its range."""
    _check_known(table, {*RESPONSE_AXES, "measured_on"}, where)
    measured_on = table.get("measured_on", "")
    if not isinstance(measured_on, str) or not measured_on.isprintable():
        raise FleetConfigError(f"{where}.measured_on = {str(measured_on)[:40]!r}: allowed text")
    axes = {}
    for axis in RESPONSE_AXES:
        if axis not in table:
            raise FleetConfigError(
                f"{where}: missing table {axis}; needs {', '.join(RESPONSE_AXES)}"
            )
        sub = table[axis]
        _check_known(sub, set(RESPONSE_FIELDS), f"{where}.{axis}")
        values = {}
        for name, (lo, hi, _) in RESPONSE_FIELDS.items():
            if name not in sub:
                raise FleetConfigError(f"{where}.{axis}: missing field {name}")
            v = sub[name]
            if not (is_finite_number(v) and lo <= v <= hi):
                raise FleetConfigError(
                    f"{where}.{axis}.{name} = {str(v)[:40]!r}: allowed {response_range(name)}"
                )
            values[name] = float(v)
        axes[axis] = AxisResponse(**values)
    return VehicleResponse(**axes, measured_on=measured_on)


def response_toml(response: VehicleResponse) -> list[str]:
    """The `[airframe.response]` tables of `response`, as TOML lines."""
    lines = ["[airframe.response]", f"measured_on = {json.dumps(response.measured_on)}"]
    for axis in RESPONSE_AXES:
        values = getattr(response, axis)
        lines += ["", f"[airframe.response.{axis}]"]
        lines += [f"{f.name} = {round(getattr(values, f.name), 4)!r}" for f in fields(values)]
    return lines


_RESPONSE_HEADER = re.compile(r"^\s*\[\s*airframe\s*\.\s*response\s*(\.[^\]]*)?\]")
_ANY_HEADER = re.compile(r"^\s*\[")


def _leading_comments(lines: list[str]) -> list[str]:
    """The comment lines that end `lines` (a table's), with the blank lines between them:
    they stand over the next header, so they are the next table's."""
    start = len(lines)
    while start > 0 and (not lines[start - 1].strip() or lines[start - 1].lstrip().startswith("#")):
        start -= 1
    while start < len(lines) and not lines[start].strip():
        start += 1
    return lines[start:]


def write_response(path: str | Path, response: VehicleResponse) -> FleetConfig:
    """Put `response` into the fleet file at `path` as its `[airframe.response]` (any earlier
    one replaced, the comments over the table after it kept, the rest of the file kept as it
    was); the file as read back."""
    path = Path(path)
    kept, skipped = [], None  # skipped: the old response's lines, while in it
    for line in read_text(path, "fleet file", FleetConfigError).split("\n"):
        if _ANY_HEADER.match(line):
            if skipped is not None and not _RESPONSE_HEADER.match(line):
                kept += _leading_comments(skipped)
            skipped = [] if _RESPONSE_HEADER.match(line) else None
        if skipped is None:
            kept.append(line)
        else:
            skipped.append(line)
    while kept and not kept[-1].strip():
        kept.pop()
    text = "\n".join([*kept, "", *response_toml(response)]) + "\n"
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise FleetConfigError(f"{path}: not valid TOML: {exc}") from exc
    parse_fleet(doc, str(path), path.parent)  # refused before anything is written
    write_atomic(path, text, stat.S_IMODE(path.stat().st_mode))
    return load_fleet(path)


def load_fleet(path: str | Path) -> FleetConfig:
    """Read a fleet file (TOML)."""
    path = Path(path)
    doc = read_toml(path, "fleet file", FleetConfigError)
    return parse_fleet(doc, str(path), path.parent)


def dump_fleet(config: FleetConfig, base_dir: Path) -> str:
    """The fleet file (TOML) of `config`, its params paths relative to `base_dir`; the
    payload model is written only where it differs from the paper's."""

    def value(v) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, tuple | list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v) if isinstance(v, int | float) else json.dumps(str(v))

    def signing(s: LinkSigning) -> str:
        key = value(os.path.relpath(s.key_path, base_dir))
        return f"signing = {{ key = {key}, link_id = {s.link_id}, required = {value(s.required)} }}"

    p = config.payload
    lines = [
        f"# Fleet file written by the ground station ({config.source}).",
        "",
        "[payload]",
        f"url = {value(p.url)}",
        f"system_id = {p.system_id}",
        f"virtual = {value(p.virtual)}",
    ]
    if p.signing is not None:
        lines.append(signing(p.signing))
    model = {
        f.name: getattr(config.model, f.name)
        for f in fields(config.model)
        if getattr(config.model, f.name) != getattr(PayloadParams(), f.name)
    }
    if model:
        lines += ["", "[payload.model]", *(f"{k} = {value(v)}" for k, v in model.items())]
    lines += ["", "[frames]", f"origins = {value(config.frames.origins)}"]
    if config.frames.heights != Frames().heights:
        lines += [f"heights = {value(config.frames.heights)}"]
    lines += [
        "",
        "[airframe]",
        f"mass_kg = {config.vehicle_mass_kg!r}",
        f"drag_n_per_mps = {config.vehicle_drag_n_per_mps!r}",
        "",
    ]
    if config.vehicle_response is not None:
        lines += [*response_toml(config.vehicle_response), ""]
    lines += ["[limits]"]
    lines += [f"{f.name} = {getattr(config.limits, f.name)!r}" for f in fields(Limits)]
    for v in config.vehicles:
        lines += [
            "",
            "[[vehicles]]",
            f"cable = {v.cable}",
            f"url = {value(v.url)}",
            f"system_id = {v.system_id}",
        ]
        if v.params_path is not None:
            rel = os.path.relpath(v.params_path, base_dir)
            lines.append(f"params = {value(rel)}")
        if v.signing is not None:
            lines.append(signing(v.signing))
    return "\n".join(lines) + "\n"


def with_urls(config: FleetConfig, vehicle_urls: list[str], payload_url: str) -> FleetConfig:
    """The same fleet reached on other links (e.g. the mock's free ports), in cable order."""
    if len(vehicle_urls) != len(config.vehicles):
        raise FleetConfigError(
            f"{config.source}: {len(vehicle_urls)} URLs for {len(config.vehicles)} vehicles"
        )
    vehicles = tuple(replace(v, url=u) for v, u in zip(config.vehicles, vehicle_urls, strict=True))
    return replace(config, vehicles=vehicles, payload=replace(config.payload, url=payload_url))

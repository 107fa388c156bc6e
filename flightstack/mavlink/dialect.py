"""The MAVLink dialect the vehicle speaks: pymavlink's `common` plus PROTOCOL_VERSION (id 300),
COMPONENT_INFORMATION (395) and COMPONENT_METADATA (397).

pymavlink's shipped dialects lack these, which QGroundControl and MAVSDK ask for. Rather than
hand-pack its bytes, the dialect is generated once with pymavlink's own mavgen from common.xml plus the
message's XML definition (as in the MAVLink repository), cached per pymavlink version, and imported.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import io
import os
import shutil
import sys
import tempfile
from pathlib import Path
from types import ModuleType

import pymavlink
from pymavlink.generator import mavgen

EXTRA_XML = """<?xml version="1.0"?>
<mavlink>
  <include>common.xml</include>
  <messages>
    <message id="300" name="PROTOCOL_VERSION">
      <description>Version and capability of protocol version.</description>
      <field type="uint16_t" name="version">Currently active MAVLink version number * 100.</field>
      <field type="uint16_t" name="min_version">Minimum MAVLink version supported</field>
      <field type="uint16_t" name="max_version">Maximum MAVLink version supported</field>
      <field type="uint8_t[8]" name="spec_version_hash">The first 8 bytes of the git hash.</field>
      <field type="uint8_t[8]" name="library_version_hash">The first 8 bytes of the git hash.</field>
    </message>
    <message id="395" name="COMPONENT_INFORMATION">
      <description>Component information message (deprecated by COMPONENT_METADATA; QGC falls back to it).</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Timestamp (time since system boot).</field>
      <field type="uint32_t" name="general_metadata_file_crc">CRC32 of the general metadata file.</field>
      <field type="char[100]" name="general_metadata_uri">MAVLink FTP URI of the general metadata file.</field>
      <field type="uint32_t" name="peripherals_metadata_file_crc">CRC32 of the peripherals metadata file.</field>
      <field type="char[100]" name="peripherals_metadata_uri">MAVLink FTP URI of the peripherals metadata file.</field>
    </message>
    <message id="397" name="COMPONENT_METADATA">
      <description>Component metadata: MAVLink FTP URI and CRC of the general metadata file.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Timestamp (time since system boot).</field>
      <field type="uint32_t" name="file_crc">CRC32 of the general metadata file.</field>
      <field type="char[100]" name="uri">MAVLink FTP URI of the general metadata file.</field>
    </message>
  </messages>
</mavlink>
"""

MODULE_NAME = "flightstack_mavlink_dialect"

#: Extension fields of today's MAVLink common.xml that pymavlink 2.4.50's copy lacks. Extensions do not enter
#: CRC_EXTRA, so frames stay compatible with peers that know only the older definition.
EXTENSIONS = {
    "MISSION_COUNT": ['<field type="uint32_t" name="opaque_id">Id of current on-vehicle mission, fence, or rally '
                      "point plan (0: not supported).</field>"],
    "MISSION_ACK": ['<field type="uint32_t" name="opaque_id">Id of new on-vehicle mission, fence, or rally point '
                    "plan (0: not supported).</field>"],
    "SET_ATTITUDE_TARGET": ['<extensions/><field type="float[3]" name="thrust_body">3D thrust setpoint in the body '
                            "NED frame, normalized to -1 .. 1</field>"],
    "MISSION_CURRENT": ['<field type="uint32_t" name="mission_id">Id of current on-vehicle mission plan.</field>',
                        '<field type="uint32_t" name="fence_id">Id of current on-vehicle fence plan.</field>',
                        '<field type="uint32_t" name="rally_points_id">Id of current on-vehicle rally point '
                        "plan.</field>"],
}


def _patch_common(text: str) -> str:
    """common.xml with the EXTENSIONS appended to their messages (each once)."""
    for name, fields in EXTENSIONS.items():
        start = text.index(f'name="{name}">')
        end = text.index("</message>", start)
        body = text[start:end]
        missing = [f for f in fields if 'name="' + f.split('name="')[1].split('"')[0] + '"' not in body]
        if missing:
            text = text[:end] + "".join(f"  {f}\n    " for f in missing) + text[end:]
    return text


def _cache_dir() -> Path:
    base = os.environ.get("FLIGHTSTACK_CACHE") or os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    version = getattr(pymavlink, "__version__", "unknown")
    digest = hashlib.sha256((EXTRA_XML + repr(EXTENSIONS)).encode()).hexdigest()[:12]
    return Path(base) / "flightstack" / f"dialect-{version}-{digest}"


def _generate(target: Path) -> None:
    source = Path(pymavlink.__file__).parent / "dialects" / "v20"
    target.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target) as tmp:
        tmpdir = Path(tmp)
        for name in ("standard.xml", "minimal.xml"):
            shutil.copy(source / name, tmpdir / name)
        (tmpdir / "common.xml").write_text(_patch_common((source / "common.xml").read_text()))
        xml = tmpdir / "flightstack.xml"
        xml.write_text(EXTRA_XML)
        out = tmpdir / f"{MODULE_NAME}.py"
        opts = mavgen.Opts(str(out), wire_protocol="2.0", language="Python3", validate=False)
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            mavgen.mavgen(opts, [str(xml)])
        os.replace(out, target / f"{MODULE_NAME}.py")  # atomic: a concurrent reader sees all or nothing


def load() -> ModuleType:
    """The generated dialect module (generating it on first use)."""
    if MODULE_NAME in sys.modules:
        return sys.modules[MODULE_NAME]
    target = _cache_dir()
    path = target / f"{MODULE_NAME}.py"
    if not path.exists():
        _generate(target)
    spec = importlib.util.spec_from_file_location(MODULE_NAME, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[MODULE_NAME] = module
    spec.loader.exec_module(module)
    return module

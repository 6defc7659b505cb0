"""Import motored cylinder-head rig files (ASAM MDF4, NI TDMS) as valveid records.

The flow: a channel map (:mod:`~valveid.io.rig.channel_map`) names the file's channels; a
reader (:mod:`~valveid.io.rig.mdf`, :mod:`~valveid.io.rig.tdms`) returns them with their
units; :mod:`~valveid.io.rig.angle` turns time into cam angle and cuts cycles and speed
steps; :mod:`~valveid.io.rig.importer` writes one record per speed step. asammdf and npTDMS
are optional: ``pip install valveid[rig]``. See docs/rig-import.md.
"""

from __future__ import annotations

from valveid.io.rig.channel_map import ChannelMap, read_channel_map
from valveid.io.rig.importer import RigImport, analyse_rig_file, import_rig_file, write_records
from valveid.io.rig.rigfile import ChannelData, RigDependencyError, RigFile

__all__ = [
    "ChannelData",
    "ChannelMap",
    "RigDependencyError",
    "RigFile",
    "RigImport",
    "analyse_rig_file",
    "import_rig_file",
    "read_channel_map",
    "write_records",
]

"""Import motored cylinder-head rig files (ASAM MDF4, NI TDMS) as valveid records.

The flow: a channel map (:mod:`~valveid.io.rig.channel_map`) names the file's channels; a
reader (:mod:`~valveid.io.rig.mdf`, :mod:`~valveid.io.rig.tdms`) returns them with their
units on one time axis; :mod:`~valveid.io.rig.coverage` finds their gaps;
:mod:`~valveid.io.rig.timeline` builds the cam angle (:mod:`~valveid.io.rig.edges`,
:mod:`~valveid.io.rig.angle`) on every continuous span and cuts it into revolutions
(:mod:`~valveid.io.rig.cycles`); :mod:`~valveid.io.rig.plateaus` finds the speed steps;
:mod:`~valveid.io.rig.statistics` resamples and averages them; :mod:`~valveid.io.rig.importer`
writes one record per step with its provenance (:mod:`~valveid.io.rig.provenance`). asammdf
and npTDMS are optional: ``pip install valveid[rig]``. See docs/rig-import.md.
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

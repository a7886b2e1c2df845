"""Content negotiation for the resources that leave as files: JSON (default), CSV or netCDF.

``/ensemble`` and ``/runs/{id}`` answer the ``Accept`` header (``service.export.negotiate``);
these are the pieces their routes share: the choice (406 naming the allowed types when nothing
fits), the ``Vary`` header, and the OpenAPI entries that declare the extra media types.
"""

from __future__ import annotations

from fastapi import Request

from .. import export
from ..errors import NotAcceptable
from ..schemas import ErrorBody

FILES: dict = {
    "description": "JSON by default; `Accept: text/csv` gives CSV with a `#` header (units, provenance) for "
                   "`pandas.read_csv(f, comment='#')`, `Accept: application/x-netcdf` netCDF-3 in CF style for "
                   "`xarray.open_dataset`",
    "content": {export.CSV: {"schema": {"type": "string"}},
                export.NETCDF: {"schema": {"type": "string", "format": "binary"}}}}
NOT_ACCEPTABLE: dict = {406: {"model": ErrorBody, "description": "the Accept header names none of "
                                                                 + ", ".join(export.MEDIA_TYPES)}}
VARY = (("Vary", "Accept"),)


def negotiated(request: Request) -> str:
    """The media type to answer in (``service.export.negotiate``); 406 naming the allowed ones if none fits."""
    accept = request.headers.get("accept")
    media = export.negotiate(accept)
    if media is None:
        raise NotAcceptable(export.not_acceptable_message(accept or ""))
    return media

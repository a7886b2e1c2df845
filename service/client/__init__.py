"""A Python client of the silolab service, for lab scripts: ``Client`` (blocking) and ``AsyncClient``.

::

    from service.client import Client, ServiceError

    with Client("http://127.0.0.1:8000", token="...") as silolab:
        fits = silolab.fits(density_g_cm3=1.56, models=["janssen", "osl"])   # a FitsRead
        for run in silolab.runs(excluded=False):                              # every page
            ...

Results are the service's own response models.  The logic (paging, ETag revalidation, retries
after 503 and dropped connections, errors, the event stream and its resumption) lives once in
``core``, without I/O; ``sync`` and ``aio`` only execute it.
"""

from ..schemas import RunCreate, StepCreate
from ..schemas.events import GapEvent, UpdateEvent
from .aio import AsyncClient
from .core import ChangeEvent
from .errors import ServiceError, ServiceUnreachable
from .sync import Client

__all__ = ["AsyncClient", "ChangeEvent", "Client", "GapEvent", "RunCreate", "ServiceError", "ServiceUnreachable",
           "StepCreate", "UpdateEvent"]

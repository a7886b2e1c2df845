"""What /docs promises is what is served: real responses validate against the strict schemas."""

from __future__ import annotations

import pytest

import models
from service.schemas.results import CampaignRead, EnsembleRead, FitsRead, PredictionsRead
from tests.test_service.factories import add_run, janssen_campaign

pytestmark = pytest.mark.slow  # see pyproject.toml: `pytest -m "not slow"` is the quick subset

RIG = {"density_g_cm3": 1.51, "diameter_cm": 3.8, "phi_w_deg": 22.0}


@pytest.fixture
def campaign(store):
    janssen_campaign(store, masses_g=(10, 40, 80, 160))
    for q in (20.0,):
        truth = models.predict("osl", {"eta1": 0.55, "eta2": 1.03}, mass_total_g=[30.0, 250.0], overload_g=q,
                               **RIG).mass_apparent_g
        for m_t, me in zip((30.0, 250.0), truth):
            for offset in (-0.5, 0.5):
                add_run(store, mass_total_g=m_t, overload_g=q, densities=[1.49, 1.53], masses=[me + offset] * 2)
    store.commit()


@pytest.mark.parametrize(("path", "schema"), [
    ("/campaign", CampaignRead),
    ("/ensemble?density_g_cm3=1.51", EnsembleRead),
    ("/fits?density_g_cm3=1.51", FitsRead),
    ("/fits?density_g_cm3=1.51&overload_g=20", FitsRead),  # 2 points: some fits cannot run
    ("/predictions?density_g_cm3=1.51&overload_g=20", PredictionsRead),
    ("/predictions?density_g_cm3=1.51&overload_g=0&mass_total_g=500", PredictionsRead),
], ids=["campaign", "ensemble", "fits", "fits-overload", "predictions", "predictions-q0"])
def test_served_json_matches_the_documented_schema(client, campaign, path, schema):
    r = client.get(path)
    assert r.status_code == 200, r.text
    schema.model_validate(r.json())


def test_schemas_of_an_empty_store(client):
    FitsRead.model_validate(client.get("/fits?density_g_cm3=1.5").json())
    CampaignRead.model_validate(client.get("/campaign").json())
    PredictionsRead.model_validate(client.get("/predictions?density_g_cm3=1.5&overload_g=10").json())


def test_openapi_documents_the_result_shapes(client):
    spec = client.get("/openapi.json").json()
    ref = spec["paths"]["/fits"]["get"]["responses"]["200"]["content"]["application/json"]["schema"]["$ref"]
    assert ref.endswith("/FitsRead")
    assert "validity" in spec["components"]["schemas"]["FitRead"]["properties"]

"""The isotropic linear-elastic column: ``elastic`` (friction fully mobilised on the whole wall) and
``elastic_coulomb`` (Coulomb wall friction driven by the plate's lowering).  See docs/theory/elastic.md."""

# Here rather than in ``model`` so that the model table can name them without loading the finite elements.
VERSION = "elastic/1"
COULOMB_VERSION = "elastic-coulomb/1"

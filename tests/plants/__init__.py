"""Plants defined outside the package, as a user would write them (``--plant tests.plants.furuta:PLANT``)."""

"""Gust studies at scale: the product of plans, controllers, gusts and seeds, on Dask."""

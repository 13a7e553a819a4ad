"""The job store: service settings, the SQL tables and their repository, the artifact store.

Imports nothing from `worker`, `api` or `pipeline`: the worker and the API both build on it.
"""

"""Developer tools: procedural test characters, the `eval` and `gallery` commands, the Khronos
glTF-Validator wrapper and the scripts beside them.

Tests, benchmarks and developers use these; the library (`pipeline`), the worker and the API
never import them, and a deployment image does not ship them (`sketch2motion eval` and
`gallery` then say they are unavailable).
"""

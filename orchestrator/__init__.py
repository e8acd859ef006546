"""The orchestrator: the public pick API, batching, routing, the client SDK and the CLI."""

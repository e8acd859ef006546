"""Server plumbing every service shares: config, error mapping, metrics, health, reflection."""

from scgrasp.server.config import ServerConfig
from scgrasp.server.runner import ServiceHandle, run_until_signal, start_server

__all__ = ["ServerConfig", "ServiceHandle", "run_until_signal", "start_server"]

"""The station controller: sequencer, safety monitor, acquisition, log, ticket and the `station` CLI."""

__version__ = "0.1.0"

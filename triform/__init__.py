"""triform: decentralized multi-robot formation control."""

__version__ = "0.1.0"

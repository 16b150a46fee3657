"""deckland common library: message schemas, key expressions, codec, parameters, zenoh config, service runtime."""

"""The angle of repose: a heap formed by lifting a filled cylinder off a plate."""

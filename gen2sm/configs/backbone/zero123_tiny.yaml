# Deprecated name of backbone=shipped (the model gen2sm ships), kept for one release.
defaults:
  - shipped
_deprecated_: "backbone=zero123_tiny is deprecated and will be removed; use backbone=shipped (the same model)"

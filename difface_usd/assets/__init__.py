"""The default head asset (numpy only): ``default_head()`` and the logic that builds it from anny."""
from __future__ import annotations

from difface_usd.assets.arkit import ARKIT_INDEX, ARKIT_NAMES
from difface_usd.assets.head import DEFAULT_HEAD_PATH, HeadAsset, HeadAssetError, default_head, load_head_asset

__all__ = ["ARKIT_INDEX", "ARKIT_NAMES", "DEFAULT_HEAD_PATH", "HeadAsset", "HeadAssetError",
           "default_head", "load_head_asset"]

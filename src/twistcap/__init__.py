"""twistcap: markerless multi-camera motion capture with ball joints in exponential coordinates
(after Pons-Moll and Rosenhahn, "Ball joints for marker-less human motion capture", WACV 2009)."""

__version__ = "0.1.0"

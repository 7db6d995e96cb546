"""Prints the method-comparison table of docs/geodesy.md: `.venv/bin/python scripts/geodesy_table.py`."""

from __future__ import annotations

from app.geodesy import reference_azimuth, wrap180

SITES = [
    ("Goseong (east coast, north)", 38.60, 128.35),
    ("Samcheok (east coast)", 37.50, 129.10),
    ("Pohang (east coast)", 36.03, 129.37),
    ("Busan (south-east)", 35.10, 129.04),
    ("Mokpo (south-west)", 34.80, 126.38),
    ("Ganghwa (west coast)", 37.75, 126.48),
    ("Jeju (south)", 33.25, 126.56),
    ("Ulleungdo (east sea)", 37.48, 130.90),
]


def main() -> None:
    sat = 113.0
    print(
        "| site | lat | lon | look az | el | geodesic | vincenty | sphere "
        "| geodesic − look | sphere − look | geodesic − sphere |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, lat, lon in SITES:
        r = {
            m: reference_azimuth(lat, lon, sat, method=m)
            for m in ("look", "geodesic", "vincenty", "sphere")
        }  # type: ignore[misc]
        look, geo, vin, sph = (r[m].azimuth_deg for m in ("look", "geodesic", "vincenty", "sphere"))
        el = r["look"].elevation_deg
        print(
            f"| {name} | {lat:.2f} | {lon:.2f} | {look:.4f} | {el:.2f} | {geo:.4f} | {vin:.4f} "
            f"| {sph:.4f} | {wrap180(geo - look):+.4f} | {wrap180(sph - look):+.4f} "
            f"| {wrap180(geo - sph):+.4f} |"
        )


if __name__ == "__main__":
    main()

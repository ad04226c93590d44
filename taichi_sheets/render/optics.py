"""Optical properties of the liquids, SI units: index of refraction, Beer–Lambert absorption and
scattering coefficients (1/m) per linear RGB channel. Water's absorption is its measured spectrum
averaged over the channels (clear at centimetre scale); honey is chosen to look right at a
centimetre (amber). Blood's absorption is whole blood's (150 g/L oxyhaemoglobin: μa = ln 10 · ε · c
with Prahl's molar extinction ε ≈ 500, 53 000 and 60 000 /(cm·M) at 650, 540 and 450 nm), so a stain
a tenth of a millimetre thick is already red and a drop nearly black-red; its scattering is the
reduced coefficient (about 15 /cm), or it would look like red glass."""
from dataclasses import dataclass


@dataclass(frozen=True)
class Optics:
    ior: float
    absorption: tuple   # σ_a, 1/m, RGB
    scattering: float   # σ_s, 1/m (grey)
    albedo: tuple       # colour of the light the medium scatters back


OPTICS = {
    "water": Optics(1.333, (0.45, 0.07, 0.02), 0.0, (1.0, 1.0, 1.0)),
    # honey: amber through a few millimetres (a rope, a coil's pile), as a jar of light amber honey
    # passes red, dims green and stops blue within a centimetre
    "honey": Optics(1.49, (30.0, 180.0, 700.0), 5.0, (0.9, 0.55, 0.12)),
    "blood": Optics(1.36, (260.0, 28000.0, 32000.0), 1500.0, (0.28, 0.015, 0.015)),   # diffuse red ~0.3 when deep
}


def optics_for(material_name: str) -> Optics:
    return OPTICS.get(material_name, OPTICS["water"])

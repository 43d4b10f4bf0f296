"""4D Gaussian-splatting reconstruction (Wu et al. 4DGS: canonical Gaussians + HexPlane deformation).

torch is imported lazily inside this package only, so the rest of vessel4d runs where
torch is absent.
"""

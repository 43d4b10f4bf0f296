# Conda environment for every rule (snakemake --use-conda). The package itself is
# installed from this repository into it. (Not exercised in CI: the project machines
# reach PyPI but not conda-forge; the README set-up with pip is the tested path.)
channels:
  - conda-forge
  - nodefaults
dependencies:
  - python=3.11
  - numpy>=1.26,<3
  - scipy>=1.11,<2
  - scikit-learn>=1.4,<2
  - h5py>=3.16,<4
  - pandas>=2.1,<4
  - plyfile>=1.0,<2
  - pyyaml>=6,<7
  - tqdm>=4.66,<5
  - pip
  - pip:
      - -e ..

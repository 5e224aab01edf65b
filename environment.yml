# conda env create -f environment.yml && conda activate pose-workbook && jupyter lab notebooks
name: pose-workbook
channels:
  - conda-forge
dependencies:
  - python=3.11
  - numpy
  - scipy
  - matplotlib
  - scikit-learn
  - scikit-image
  - trimesh
  - tqdm
  - jupyterlab
  - ipywidgets
  - ipympl
  - pytorch
  - pip
  - pip:
      - opencv-python-headless
      - embreex
      - meshcat
      - -e ".[dev]"

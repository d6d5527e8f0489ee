site_name: vfensemble
site_description: Ensemble simulation, analysis and tuning of segmented body-cover vocal fold models (Wei 2012)
docs_dir: docs
site_dir: site
# Every warning (a broken link, a reference mkdocstrings cannot resolve, a docstring whose
# sections do not match the signature) fails `mkdocs build --strict`, which .ci/run runs.
strict: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
theme:
  name: mkdocs
nav:
  - Home: index.md
  - Tour: tour.md
  - Model: model.md
  - Tuning and the region: tuning.md
  - The posterior of the plane: posterior.md
  - Analysis methods: analysis.md
  - Model readings and fidelity: readings.md
  - Extraction and segmentation: extraction.md
  - Real clinical clips: real_clips.md
  - Performance: performance.md
  - Data and licences: data.md
  - Architecture: architecture.md
  - API reference: api.md
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            heading_level: 3
            members_order: source
            separate_signature: true
            show_signature_annotations: true
            signature_crossrefs: false
            filters: ["!^_"]

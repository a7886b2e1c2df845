site_name: silolab
site_description: Acquisition and live analysis for granular-column (Janssen silo) experiments
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.superfences
  - pymdownx.highlight
extra_javascript:
  # KaTeX renders the equations; with no network the page shows the TeX source, still readable.
  - https://cdn.jsdelivr.net/npm/katex@0.16/dist/katex.min.js
  - https://cdn.jsdelivr.net/npm/katex@0.16/dist/contrib/auto-render.min.js
  - javascripts/katex.js
extra_css:
  - https://cdn.jsdelivr.net/npm/katex@0.16/dist/katex.min.css
plugins:
  - search
  # The order of pages comes from the .pages file in each folder; "..." there takes in every page
  # not named, so a guide page added later is in the site without touching this file.
  - awesome-pages
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy  # the docstrings are numpydoc (Parameters, Returns sections)
            show_source: false
            show_root_heading: true
            show_submodules: false
            members_order: source
            filters: ["!^_", "!^__all__$"]
            show_attribute_values: false
            separate_signature: true
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

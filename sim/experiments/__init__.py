"""The paper's three studies (spec §5) as resumable experiments with a report each.

    settings.py         presets (quick, paper) and every setting a study reads
    units.py            evolution and evaluation units: a folder each, a done-marker last
    records.py          the flat records a report is computed from
    stats.py            E2/E1, tolerance, t-tests
    error_tolerance.py, flexibility.py, scalability.py   one module per study
    report.py           report.md, experiment.json, figures redrawn from the records
    commands.py         `harvester experiment error-tolerance|flexibility|scalability`
"""

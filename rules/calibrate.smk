# One calibration per rig session (config/sessions.tsv), shared by the session's trials.


rule calibrate:
    input:
        images=session_calibration_input,
    output:
        calibration="results/sessions/{session}/calibration.h5",
        cameras=report(
            "results/sessions/{session}/cameras.csv",
            caption="../workflow/report/calibration_cameras.rst",
            category="Calibration",
            subcategory="{session}",
        ),
        corners=report(
            "results/sessions/{session}/corners.png",
            caption="../workflow/report/calibration_corners.rst",
            category="Calibration",
            subcategory="{session}",
        ),
        rig=report(
            "results/sessions/{session}/rig.png",
            caption="../workflow/report/calibration_rig.rst",
            category="Calibration",
            subcategory="{session}",
        ),
    log:
        "results/logs/sessions/{session}/calibrate.log",
    benchmark:
        "results/benchmarks/sessions/{session}/calibrate.tsv"
    conda:
        "../envs/vessel4d.yaml"
    params:
        options=calibration_options,
        session="{session}",
        code=stage_digest("calibrate"),
    script:
        "../workflow/scripts/calibrate.py"

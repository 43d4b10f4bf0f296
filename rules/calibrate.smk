# One calibration per rig session (config/sessions.tsv), shared by the session's trials.


rule calibrate:
    input:
        images=session_calibration_input,
    output:
        calibration=results_path("sessions/{session}/calibration.h5"),
        cameras=report(
            results_path("sessions/{session}/cameras.csv"),
            caption="../workflow/report/calibration_cameras.rst",
            category="Calibration",
            subcategory="{session}",
        ),
    log:
        results_path("logs/sessions/{session}/calibrate.log"),
    benchmark:
        results_path("benchmarks/sessions/{session}/calibrate.tsv")
    params:
        options=calibration_options,
        session="{session}",
        code=script_code("calibrate"),
    script:
        "../workflow/scripts/calibrate.py"


# The figures are drawn from calibration.h5 and the stills in a job of their own, so
# that editing a figure reruns no calibration.
rule calibration_report:
    input:
        images=session_calibration_input,
        calibration=results_path("sessions/{session}/calibration.h5"),
    output:
        corners=report(
            results_path("sessions/{session}/corners.png"),
            caption="../workflow/report/calibration_corners.rst",
            category="Calibration",
            subcategory="{session}",
        ),
        rig=report(
            results_path("sessions/{session}/rig.png"),
            caption="../workflow/report/calibration_rig.rst",
            category="Calibration",
            subcategory="{session}",
        ),
    log:
        results_path("logs/sessions/{session}/calibration_report.log"),
    params:
        session="{session}",
        code=script_code("calibration_report"),
    script:
        "../workflow/scripts/calibration_report.py"

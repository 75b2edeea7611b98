/* nop's C ABI from C (C11, -Wall -Wextra -Werror -pedantic): a NULL pointer, a wrong length, a
 * zero, freed or other kind's handle, bad text and bad JSON each get their status and a message,
 * and nothing crashes. tests/test_c_abi.py builds it against libnop.so and runs it; it prints one
 * line per check and exits 1 at the first that fails. */
#include <nop.h>

#include <stdio.h>
#include <string.h>

static int failures = 0;

static void expect(const char *what, NopStatus got, NopStatus want, const char *needle) {
    const char *message = nop_last_error_message();
    int ok = got == want && (needle == NULL || strstr(message, needle) != NULL);
    printf("%s %s: %s%s%s\n", ok ? "ok" : "FAIL", what, nop_status_name((int32_t)got), got == NOP_STATUS_OK ? "" : ": ",
           got == NOP_STATUS_OK ? "" : message);
    if (!ok) {
        printf("  expected %s%s%s\n", nop_status_name((int32_t)want), needle ? " with " : "", needle ? needle : "");
        failures += 1;
    }
}

int main(void) {
    NopRobot robot = {0};
    NopConfig config = {0};
    NopCompensator comp = {0};
    double x[12] = {0}, u[6] = {0};
    bool used = false;
    const char *json = "{\"predictor_step\": 0.02}";

    expect("xarm6", nop_robot_xarm6(&robot), NOP_STATUS_OK, NULL);
    expect("config", nop_config_from_json(json, strlen(json), &config), NOP_STATUS_OK, NULL);
    expect("new", nop_compensator_new(robot, config, "numerical", NULL, NULL, NOP_GUARD_DEFAULT, NULL, &comp), NOP_STATUS_OK, NULL);

    expect("measure x NULL", nop_compensator_measure(comp, 0.0, NULL, 12, &used), NOP_STATUS_NULL_POINTER, "x must not be NULL");
    expect("measure x of 11", nop_compensator_measure(comp, 0.0, x, 11, &used), NOP_STATUS_SHAPE_ERROR, "x has length 11, expected 12");
    expect("measure", nop_compensator_measure(comp, 0.0, x, 12, &used), NOP_STATUS_OK, NULL);
    expect("command u NULL", nop_compensator_command(comp, 0.0, NULL, 6), NOP_STATUS_NULL_POINTER, "u must not be NULL");
    expect("command u of 12", nop_compensator_command(comp, 0.0, u, 12), NOP_STATUS_SHAPE_ERROR, "expected 6");
    expect("command", nop_compensator_command(comp, 0.0, u, 6), NOP_STATUS_OK, NULL);
    expect("command twice in a tick", nop_compensator_command(comp, 0.0, u, 6), NOP_STATUS_INPUT_ERROR, "input error");
    expect("stats NULL", nop_compensator_stats(comp, NULL), NOP_STATUS_NULL_POINTER, "out");

    expect("free", nop_compensator_free(comp), NOP_STATUS_OK, NULL);
    expect("command after free", nop_compensator_command(comp, 0.001, u, 6), NOP_STATUS_INVALID_HANDLE, "was freed");
    expect("measure after free", nop_compensator_measure(comp, 0.001, x, 12, NULL), NOP_STATUS_INVALID_HANDLE, "was freed");
    expect("free twice", nop_compensator_free(comp), NOP_STATUS_INVALID_HANDLE, "was freed");
    NopCompensator zero = {0};
    expect("zero handle", nop_compensator_command(zero, 0.0, u, 6), NOP_STATUS_INVALID_HANDLE, "zero compensator handle");
    NopCompensator robot_as_compensator = {robot.id};
    expect("a robot's handle", nop_compensator_free(robot_as_compensator), NOP_STATUS_INVALID_HANDLE, "not a compensator handle");

    expect("urdf NULL", nop_robot_from_urdf_text(NULL, 10, &robot), NOP_STATUS_NULL_POINTER, "text");
    expect("urdf garbage", nop_robot_from_urdf_text("<robot", 6, &robot), NOP_STATUS_URDF_ERROR, "URDF error in <string>");
    expect("urdf missing file", nop_robot_from_urdf_path("/no/such.urdf", &robot), NOP_STATUS_URDF_ERROR, "/no/such.urdf");
    expect("json field", nop_config_from_json("{\"dtt\": 1}", 10, &config), NOP_STATUS_CONFIG_ERROR, "dtt");
    expect("out NULL", nop_config_default(NULL), NOP_STATUS_NULL_POINTER, "out");
    expect("unknown status name", strcmp(nop_status_name(99), "NOP_STATUS_UNKNOWN") == 0 ? NOP_STATUS_OK : NOP_STATUS_INTERNAL_ERROR,
           NOP_STATUS_OK, NULL);
    printf("%s (nop %s)\n", failures ? "FAILED" : "all checks passed", nop_version());
    return failures ? 1 : 0;
}

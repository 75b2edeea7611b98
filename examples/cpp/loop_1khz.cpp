// A 1 kHz control loop in C++ against nop's C ABI (nop.h): the plant is the robot itself in
// this program (nop's own RK4 step of its dynamics), its input the command of D earlier (a FIFO
// of D/dt ticks, filled with the holding input before t = 0), and a measurement of its state,
// with noise, reaches the compensator every 50 ms. Each tick calls nop_compensator_measure
// (when a measurement arrives) and nop_compensator_command, timed around those two calls.
//
//   g++ -std=c++17 -O2 loop_1khz.cpp $(pkg-config --cflags --libs nop) -Wl,-rpath,$(pkg-config --variable=libdir nop)
//   ./a.out [--seconds S] [--config JSON] [--urdf PATH] [--unpaced] [--log PATH]
//
// --log writes every measurement ("m t x...") and command ("c t u...") with 17 significant
// digits, so that another program can replay the measurements (tests/test_c_abi.py does, through
// Python's nop.Compensator, and compares the commands bit for bit). Without --unpaced the loop
// sleeps until each 1 ms deadline and counts the ticks that overran theirs.
#include <nop.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <random>
#include <string>
#include <thread>
#include <vector>

namespace {

void check(NopStatus status, const char* call) {
    if (status != NOP_STATUS_OK) {
        std::fprintf(stderr, "%s failed: %s (%s)\n", call, nop_last_error_message(), nop_status_name(status));
        std::exit(1);
    }
}

void log_row(std::FILE* log, char kind, double t, const std::vector<double>& values) {
    if (log == nullptr) return;
    std::fprintf(log, "%c %.17g", kind, t);
    for (double v : values) std::fprintf(log, " %.17g", v);
    std::fputc('\n', log);
}

}  // namespace

int main(int argc, char** argv) {
    double seconds = 5.0;
    std::string config_json = R"({"predictor_step": 0.02})";
    const char* urdf = nullptr;
    const char* log_path = nullptr;
    bool paced = true;
    for (int i = 1; i < argc; ++i) {
        std::string a = argv[i];
        if (a == "--seconds" && i + 1 < argc) seconds = std::atof(argv[++i]);
        else if (a == "--config" && i + 1 < argc) config_json = argv[++i];
        else if (a == "--urdf" && i + 1 < argc) urdf = argv[++i];
        else if (a == "--log" && i + 1 < argc) log_path = argv[++i];
        else if (a == "--unpaced") paced = false;
        else {
            std::fprintf(stderr, "usage: %s [--seconds S] [--config JSON] [--urdf PATH] [--unpaced] [--log PATH]\n", argv[0]);
            return 2;
        }
    }

    NopRobot robot{};
    check(urdf ? nop_robot_from_urdf_path(urdf, &robot) : nop_robot_xarm6(&robot), "robot");
    NopConfig config{};
    check(nop_config_from_json(config_json.data(), config_json.size(), &config), "nop_config_from_json");
    NopCompensator comp{};
    check(nop_compensator_new(robot, config, "numerical", nullptr, nullptr, NOP_GUARD_DEFAULT, nullptr, &comp),
          "nop_compensator_new");
    size_t nv = 0;
    double dt = 0.0, delay = 0.0;
    check(nop_robot_nv(robot, &nv), "nop_robot_nv");
    check(nop_config_dt(config, &dt), "nop_config_dt");
    check(nop_config_delay(config, &delay), "nop_config_delay");
    const long ticks = std::lround(seconds / dt);
    const long delay_ticks = std::lround(delay / dt);
    const long sample_every = std::lround(0.05 / dt);  // a measurement every 50 ms

    std::FILE* log = log_path ? std::fopen(log_path, "w") : nullptr;
    if (log_path && log == nullptr) {
        std::fprintf(stderr, "cannot write %s\n", log_path);
        return 1;
    }
    if (log) std::fprintf(log, "# config %s\n# nv %zu dt %.17g delay_ticks %ld\n", config_json.c_str(), nv, dt, delay_ticks);

    // The plant: its state, and the inputs in flight (it receives each command delay_ticks later).
    std::vector<double> x(2 * nv, 0.0), hold(nv), u(nv), measured(2 * nv);
    check(nop_compensator_holding_input(comp, x.data(), x.size(), hold.data(), hold.size()), "nop_compensator_holding_input");
    std::deque<std::vector<double>> in_flight(static_cast<size_t>(delay_ticks), hold);
    std::mt19937_64 rng(7);
    std::normal_distribution<double> noise(0.0, 1e-3);

    std::vector<double> tick_ns;
    tick_ns.reserve(static_cast<size_t>(ticks));
    long overruns = 0;
    auto deadline = std::chrono::steady_clock::now();
    for (long k = 0; k < ticks; ++k) {
        const double t = static_cast<double>(k) * dt;
        const bool sample = k % sample_every == 0;
        if (sample) {
            for (size_t i = 0; i < x.size(); ++i) measured[i] = x[i] + noise(rng);
        }
        auto start = std::chrono::steady_clock::now();
        if (sample) check(nop_compensator_measure(comp, t, measured.data(), measured.size(), nullptr), "nop_compensator_measure");
        check(nop_compensator_command(comp, t, u.data(), u.size()), "nop_compensator_command");
        auto end = std::chrono::steady_clock::now();
        tick_ns.push_back(std::chrono::duration<double, std::nano>(end - start).count());
        if (sample) log_row(log, 'm', t, measured);
        log_row(log, 'c', t, u);
        // The plant's step under the input that arrives now (sent delay_ticks ago).
        in_flight.push_back(u);
        const std::vector<double> arrived = in_flight.front();
        in_flight.pop_front();
        check(nop_robot_rk4_step(robot, x.data(), x.size(), arrived.data(), arrived.size(), dt), "nop_robot_rk4_step");
        if (paced) {
            deadline += std::chrono::nanoseconds(std::lround(dt * 1e9));
            if (std::chrono::steady_clock::now() > deadline) ++overruns;
            std::this_thread::sleep_until(deadline);
        }
    }
    if (log && std::fclose(log) != 0) {
        std::fprintf(stderr, "cannot write %s\n", log_path);
        return 1;
    }

    NopStats stats{};
    check(nop_compensator_stats(comp, &stats), "nop_compensator_stats");
    std::vector<double> sorted = tick_ns;
    std::sort(sorted.begin(), sorted.end());
    auto quantile = [&](double q) { return sorted[static_cast<size_t>(q * static_cast<double>(sorted.size() - 1))] / 1e3; };
    std::printf("%ld ticks of %g ms (%s), %llu measurements, %llu commands; final q0 = %.4f rad\n", ticks, dt * 1e3,
                paced ? "paced" : "unpaced", static_cast<unsigned long long>(stats.measurements),
                static_cast<unsigned long long>(stats.commands), x[0]);
    std::printf("measure + command from C++: median %.2f us, p99 %.2f us, max %.2f us", quantile(0.5), quantile(0.99),
                sorted.back() / 1e3);
    if (paced) std::printf("; %ld ticks overran their 1 ms deadline", overruns);
    std::printf("\n");
    check(nop_compensator_free(comp), "nop_compensator_free");
    check(nop_config_free(config), "nop_config_free");
    check(nop_robot_free(robot), "nop_robot_free");
    return 0;
}

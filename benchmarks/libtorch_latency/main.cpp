// Batch-1 latency of an exported controller loaded by libtorch.
//
//   latency PROGRAM.pt [INPUTS=8] [CALLS=20000] [REPEATS=5] [LEAD...]
//
// Loads the TorchScript program with torch::jit::load, feeds [LEAD..., 1, INPUTS] inputs (LEAD:
// the population dims of a population program, none by default; fixed random
// values in [0, 2), the last one in [-1, 1): sonar ranges and a bearing for P1's HFLC), warms up,
// then times REPEATS blocks of CALLS calls each on one thread under InferenceMode and prints the
// median and best microseconds per call and the first output row (to compare with Python).
// Wall time and this thread's CPU time are both reported: on a loaded machine the wall time
// includes the time the thread waited for a core, the CPU time does not.
#include <ATen/Parallel.h>
#include <torch/script.h>

#include <time.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <vector>

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: %s PROGRAM.pt [INPUTS=8] [CALLS=20000] [REPEATS=5]\n", argv[0]);
    return 2;
  }
  const int inputs = argc > 2 ? std::atoi(argv[2]) : 8;
  const int calls = argc > 3 ? std::atoi(argv[3]) : 20000;
  const int repeats = argc > 4 ? std::atoi(argv[4]) : 5;
  std::vector<int64_t> shape;
  for (int a = 5; a < argc; ++a) shape.push_back(std::atoll(argv[a]));
  shape.push_back(1);
  shape.push_back(inputs);
  at::set_num_threads(1);
  c10::InferenceMode guard;
  torch::jit::Module program = torch::jit::load(argv[1]);
  program.eval();
  torch::manual_seed(0);
  torch::Tensor x = torch::rand(shape) * 2.0;
  x.select(-1, inputs - 1).sub_(1.0);
  std::vector<torch::jit::IValue> args{x};
  torch::Tensor y;
  for (int i = 0; i < 2000; ++i) y = program.forward(args).toTensor();
  auto cpu_us = [] {
    timespec ts;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return ts.tv_sec * 1e6 + ts.tv_nsec * 1e-3;
  };
  std::vector<double> per_call, per_call_cpu;
  for (int r = 0; r < repeats; ++r) {
    auto t0 = std::chrono::steady_clock::now();
    double c0 = cpu_us();
    for (int i = 0; i < calls; ++i) y = program.forward(args).toTensor();
    double c1 = cpu_us();
    auto t1 = std::chrono::steady_clock::now();
    per_call.push_back(std::chrono::duration<double, std::micro>(t1 - t0).count() / calls);
    per_call_cpu.push_back((c1 - c0) / calls);
  }
  std::sort(per_call.begin(), per_call.end());
  std::sort(per_call_cpu.begin(), per_call_cpu.end());
  std::printf("program %s\ninput %s  calls %d x %d\n", argv[1], c10::str(x.sizes()).c_str(), repeats, calls);
  std::printf("us_per_call median %.2f best %.2f\n", per_call[per_call.size() / 2], per_call.front());
  std::printf("cpu_us_per_call median %.2f best %.2f\n", per_call_cpu[per_call_cpu.size() / 2], per_call_cpu.front());
  std::printf("output");
  auto flat = y.reshape({-1});
  for (int64_t k = 0; k < flat.numel(); ++k) std::printf(" %.6f", flat[k].item<float>());
  std::printf("\n");
  return 0;
}

// Test main: reseeds every RNG before each test (as COLMAP's gtest main does), so tests do not
// depend on their order.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cstdlib>

namespace {

class ReseedListener : public ::testing::EmptyTestEventListener {
  void OnTestStart(const ::testing::TestInfo&) override {
    torch::manual_seed(0);
    std::srand(0);
  }
};

}  // namespace

int main(int argc, char** argv) {
  ::testing::InitGoogleTest(&argc, argv);
  ::testing::UnitTest::GetInstance()->listeners().Append(new ReseedListener);
  torch::set_num_threads(2);
  return RUN_ALL_TESTS();
}

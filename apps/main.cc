#include <cstdio>
int main() { std::puts("criticvla"); return 0; }

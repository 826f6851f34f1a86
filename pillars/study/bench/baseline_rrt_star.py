"""Baseline for `pillars bench planning`: a plain, list-based RRT* in the style of the PythonRobotics RRT* that
the original system adapted (original-system.md §b.2, §c.4), re-implemented here for comparison only.

Faithful to that style on purpose: a Python list of Node objects, per-node Python loops for the nearest
node, the near nodes and every collision check, `steer` in path_resolution steps, collision tested only at
the points of each node's path (squared distance ≤ radius²), cost = Euclidean length, choose-parent and
rewire within r = min(connect_circle_dist·sqrt(ln n / n), expand_dis), cost propagation to the leaves by a
scan over all nodes, a 5 % goal bias, and all max_iter iterations run (search_until_max_iter).  It has no
time, no prediction and no turn limit (the original's absolute-heading clamp was a bug, §c.4).
Only deliberate change: near-node indices come from enumerate, not `dist_list.index(d)` (which returns the
first of equal distances and is quadratic), so the baseline is not slowed by a quirk.
"""
from __future__ import annotations

import math
import random


class Node:
    def __init__(self, x: float, y: float):
        self.x = x
        self.y = y
        self.path_x: list[float] = []
        self.path_y: list[float] = []
        self.parent: Node | None = None
        self.cost = 0.0


class RRTStarBaseline:
    def __init__(self, start, goal, obstacle_list, rand_area, expand_dis=0.2, path_resolution=0.2,
                 goal_sample_rate=5, max_iter=700, connect_circle_dist=1.5, search_until_max_iter=True,
                 seed: int | None = None):
        """obstacle_list: [(x, y, radius)]; rand_area: (x_min, x_max, y_min, y_max)."""
        self.start = Node(float(start[0]), float(start[1]))
        self.end = Node(float(goal[0]), float(goal[1]))
        self.x_min, self.x_max, self.y_min, self.y_max = (float(v) for v in rand_area)
        self.expand_dis = expand_dis
        self.path_resolution = path_resolution
        self.goal_sample_rate = goal_sample_rate
        self.max_iter = max_iter
        self.obstacle_list = [(float(x), float(y), float(r)) for x, y, r in obstacle_list]
        self.connect_circle_dist = connect_circle_dist
        self.search_until_max_iter = search_until_max_iter
        self.goal_node = Node(self.end.x, self.end.y)
        self.node_list: list[Node] = []
        self.rand = random.Random(seed)

    # -- the search ---------------------------------------------------------------------------------------------
    def planning(self):
        """Returns the path [[x, y], ...] from the goal back to the start, or None."""
        self.node_list = [self.start]
        for _ in range(self.max_iter):
            rnd = self.get_random_node()
            nearest_ind = self.get_nearest_node_index(self.node_list, rnd)
            new_node = self.steer(self.node_list[nearest_ind], rnd, self.expand_dis)
            near_node = self.node_list[nearest_ind]
            new_node.cost = near_node.cost + math.hypot(new_node.x - near_node.x, new_node.y - near_node.y)
            if self.check_collision(new_node, self.obstacle_list):
                near_inds = self.find_near_nodes(new_node)
                node_with_updated_parent = self.choose_parent(new_node, near_inds)
                if node_with_updated_parent:
                    self.rewire(node_with_updated_parent, near_inds)
                    self.node_list.append(node_with_updated_parent)
                else:
                    self.node_list.append(new_node)
            if not self.search_until_max_iter and new_node:
                last_index = self.search_best_goal_node()
                if last_index is not None:
                    return self.generate_final_course(last_index)
        last_index = self.search_best_goal_node()
        if last_index is not None:
            return self.generate_final_course(last_index)
        return None

    def get_random_node(self) -> Node:
        if self.rand.randint(0, 100) > self.goal_sample_rate:
            return Node(self.rand.uniform(self.x_min, self.x_max), self.rand.uniform(self.y_min, self.y_max))
        return Node(self.end.x, self.end.y)

    @staticmethod
    def get_nearest_node_index(node_list, rnd_node) -> int:
        dlist = [(node.x - rnd_node.x) ** 2 + (node.y - rnd_node.y) ** 2 for node in node_list]
        return dlist.index(min(dlist))

    @staticmethod
    def calc_distance_and_angle(from_node, to_node):
        dx = to_node.x - from_node.x
        dy = to_node.y - from_node.y
        return math.hypot(dx, dy), math.atan2(dy, dx)

    def steer(self, from_node, to_node, extend_length=float("inf")) -> Node:
        new_node = Node(from_node.x, from_node.y)
        d, theta = self.calc_distance_and_angle(new_node, to_node)
        new_node.path_x = [new_node.x]
        new_node.path_y = [new_node.y]
        if extend_length > d:
            extend_length = d
        n_expand = math.floor(extend_length / self.path_resolution)
        for _ in range(n_expand):
            new_node.x += self.path_resolution * math.cos(theta)
            new_node.y += self.path_resolution * math.sin(theta)
            new_node.path_x.append(new_node.x)
            new_node.path_y.append(new_node.y)
        d, _ = self.calc_distance_and_angle(new_node, to_node)
        if d <= self.path_resolution:
            new_node.path_x.append(to_node.x)
            new_node.path_y.append(to_node.y)
            new_node.x = to_node.x
            new_node.y = to_node.y
        new_node.parent = from_node
        return new_node

    @staticmethod
    def check_collision(node, obstacle_list) -> bool:
        """True = safe: every point of the node's path is outside every circle."""
        if node is None:
            return False
        for ox, oy, size in obstacle_list:
            d_list = [(ox - x) ** 2 + (oy - y) ** 2 for x, y in zip(node.path_x, node.path_y)]
            if min(d_list) <= size ** 2:
                return False
        return True

    def find_near_nodes(self, new_node) -> list[int]:
        nnode = len(self.node_list) + 1
        r = self.connect_circle_dist * math.sqrt(math.log(nnode) / nnode)
        r = min(r, self.expand_dis)
        dist_list = [(node.x - new_node.x) ** 2 + (node.y - new_node.y) ** 2 for node in self.node_list]
        return [i for i, d in enumerate(dist_list) if d <= r ** 2]

    def calc_new_cost(self, from_node, to_node) -> float:
        d, _ = self.calc_distance_and_angle(from_node, to_node)
        return from_node.cost + d

    def choose_parent(self, new_node, near_inds):
        if not near_inds:
            return None
        costs = []
        for i in near_inds:
            near_node = self.node_list[i]
            t_node = self.steer(near_node, new_node)
            if t_node and self.check_collision(t_node, self.obstacle_list):
                costs.append(self.calc_new_cost(near_node, new_node))
            else:
                costs.append(float("inf"))
        min_cost = min(costs)
        if min_cost == float("inf"):
            return None
        min_ind = near_inds[costs.index(min_cost)]
        new_node = self.steer(self.node_list[min_ind], new_node)
        new_node.cost = min_cost
        return new_node

    def rewire(self, new_node, near_inds) -> None:
        for i in near_inds:
            near_node = self.node_list[i]
            edge_node = self.steer(new_node, near_node)
            if not edge_node:
                continue
            edge_node.cost = self.calc_new_cost(new_node, near_node)
            no_collision = self.check_collision(edge_node, self.obstacle_list)
            improved_cost = near_node.cost > edge_node.cost
            if no_collision and improved_cost:
                for node in self.node_list:
                    if node.parent is self.node_list[i]:
                        node.parent = edge_node
                self.node_list[i] = edge_node
                self.propagate_cost_to_leaves(self.node_list[i])

    def propagate_cost_to_leaves(self, parent_node) -> None:
        for node in self.node_list:
            if node.parent is parent_node:
                node.cost = self.calc_new_cost(parent_node, node)
                self.propagate_cost_to_leaves(node)

    def calc_dist_to_goal(self, x, y) -> float:
        return math.hypot(x - self.end.x, y - self.end.y)

    def search_best_goal_node(self):
        dist_to_goal_list = [self.calc_dist_to_goal(n.x, n.y) for n in self.node_list]
        goal_inds = [i for i, d in enumerate(dist_to_goal_list) if d <= self.expand_dis]
        safe_goal_inds = []
        for goal_ind in goal_inds:
            t_node = self.steer(self.node_list[goal_ind], self.goal_node)
            if self.check_collision(t_node, self.obstacle_list):
                safe_goal_inds.append(goal_ind)
        if not safe_goal_inds:
            return None
        safe_goal_costs = [self.node_list[i].cost + self.calc_dist_to_goal(self.node_list[i].x, self.node_list[i].y)
                           for i in safe_goal_inds]
        min_cost = min(safe_goal_costs)
        for i, cost in zip(safe_goal_inds, safe_goal_costs):
            if cost == min_cost:
                return i
        return None

    def generate_final_course(self, goal_ind):
        path = [[self.end.x, self.end.y]]
        node = self.node_list[goal_ind]
        while node.parent is not None:
            path.append([node.x, node.y])
            node = node.parent
        path.append([node.x, node.y])
        return path
